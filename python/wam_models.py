"""The WAM zoo's stand-in models: FastWAM-style and Motus-style (see docs/ZOO.md).

The module tree, parameter names and equations are the contract shared with the burn port
(tempo-backends/src/burn/) and the ONNX / TorchScript exports; do not rename submodules.
Every forward is written batch-generic (reshapes use -1 for the batch axis, constants are built
from the inputs with *_like) so that torch.jit.trace and the ONNX export keep a dynamic batch.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch import nn

STATE_DIM = 16
ACTION_DIM = 5
LN_EPS = 1e-5


@dataclass
class FastWamArch:
    d: int = 128
    heads: int = 4
    layers: int = 2
    ctx: int = 4
    enc_hidden: int = 256
    mlp_hidden: int = 512
    flow_steps: int = 5
    attention_step: int = 3
    future: int = 8
    # Side in pixels of the square RGB image the encoder also reads (0: state only) and the
    # channels of the CNN's first convolution (docs/ZOO.md, "Images").
    image: int = 0
    cnn: int = 16
    # The most committed actions the model was trained to continue (training-time action
    # conditioning, docs/OVERLAP.md; 0: trained without). Written to the card only when set.
    prefix_conditioning: int = 0

    def to_dict(self) -> dict:
        d = asdict(self)
        if not d["prefix_conditioning"]:
            del d["prefix_conditioning"]
        return d


@dataclass
class MotusArch:
    enc_hidden: int = 192
    feature: int = 96
    latent: int = 32
    gru_hidden: int = 128

    def to_dict(self) -> dict:
        return asdict(self)


FASTWAM_HORIZON = 32
FASTWAM_EXECUTION = 24
MOTUS_HORIZON = 16
MOTUS_EXECUTION = 16

# Offset (in frames) between consecutive future states the FastWAM auxiliary head predicts.
FUTURE_STRIDE = 4


def silu(x: torch.Tensor) -> torch.Tensor:
    """SiLU(x) = x * sigmoid(x) (the fused kernel; ONNX exports it as Sigmoid and Mul)."""
    return torch.nn.functional.silu(x)


# --------------------------------------------------------------------------------------------
# FastWAM-style
# --------------------------------------------------------------------------------------------


# Every convolution of the image CNN: kernel 4, stride 2, padding 1 (halves the side).
CONV_KERNEL, CONV_STRIDE, CONV_PADDING = 4, 2, 1
CONV_LAYERS = 4


class ImageEncoder(nn.Module):
    """fc(flatten(SiLU(conv4(... SiLU(conv1(image)))))): image [B, 3, side, side] in [0, 1].

    Channels c, 2c, 2c, 2c; each convolution halves the side, so `fc` reads 2c * (side / 16)^2
    values. `fc` starts at zero, so a model continued from a state-only one (train_wam.py --init)
    starts out computing exactly what that model computed.
    """

    def __init__(self, side: int, c: int, enc_hidden: int):
        super().__init__()
        if side % 16 != 0 or side < 16:
            raise ValueError(f"image side {side} must be a multiple of 16")
        chans = [3, c, 2 * c, 2 * c, 2 * c]
        self.convs = nn.ModuleList([nn.Conv2d(chans[i], chans[i + 1], CONV_KERNEL, CONV_STRIDE, CONV_PADDING)
                                    for i in range(CONV_LAYERS)])
        self.fc = nn.Linear(2 * c * (side // 16) ** 2, enc_hidden)
        nn.init.zeros_(self.fc.weight)
        nn.init.zeros_(self.fc.bias)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        x = image
        for conv in self.convs:
            x = silu(conv(x))
        return self.fc(x.reshape(x.size(0), -1))


class FastWamEncoder(nn.Module):
    """features = norm(fc2(SiLU(fc1(concat(state, task)) [+ image(image)]))).

    The image term (module `image`, an [`ImageEncoder`]) exists when the arch's `image` side is
    not 0.
    """

    def __init__(self, state_dim: int, num_tasks: int, enc_hidden: int, d: int, image: int = 0, cnn: int = 16):
        super().__init__()
        self.fc1 = nn.Linear(state_dim + num_tasks, enc_hidden)
        self.fc2 = nn.Linear(enc_hidden, d)
        self.norm = nn.LayerNorm(d, eps=LN_EPS)
        self.image = ImageEncoder(image, cnn, enc_hidden) if image else None

    def forward(self, state: torch.Tensor, task: torch.Tensor, image: torch.Tensor | None = None) -> torch.Tensor:
        h = self.fc1(torch.cat([state, task], dim=-1))
        if self.image is not None:
            h = h + self.image(image)
        return self.norm(self.fc2(silu(h)))


class Encoder(nn.Module):
    """The FastWAM-style encoder alone (encoder.* files): state_dict keys `enc.*`.

    forward(state, task) -> features, or forward(state, task, image) for an image model.
    """

    def __init__(self, enc: FastWamEncoder):
        super().__init__()
        self.enc = enc

    def forward(self, state: torch.Tensor, task: torch.Tensor, image: torch.Tensor | None = None) -> torch.Tensor:
        return self.enc(state, task, image)


class Attention(nn.Module):
    """Multi-head attention with its own q, k, v, o projections; no mask."""

    def __init__(self, d: int, heads: int):
        super().__init__()
        assert d % heads == 0, "d must be divisible by heads"
        self.heads = heads
        self.head_dim = d // heads
        self.scale = 1.0 / math.sqrt(self.head_dim)
        self.q = nn.Linear(d, d)
        self.k = nn.Linear(d, d)
        self.v = nn.Linear(d, d)
        self.o = nn.Linear(d, d)

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        # [B, L, d] -> [B, heads, L, head_dim]
        return x.reshape(-1, x.size(1), self.heads, self.head_dim).transpose(1, 2)

    def forward(self, q_in: torch.Tensor, kv_in: torch.Tensor,
                need_probs: bool = True) -> tuple[torch.Tensor, torch.Tensor | None]:
        q = self._split(self.q(q_in))
        k = self._split(self.k(kv_in))
        v = self._split(self.v(kv_in))
        if not need_probs:
            # Training shortcut: the same softmax(Q K^T / sqrt(head_dim)) V, fused. The exported
            # graphs always take the explicit path below (they return the probabilities).
            out = torch.nn.functional.scaled_dot_product_attention(q, k, v, scale=self.scale).transpose(1, 2)
            return self.o(out.reshape(-1, out.size(1), self.heads * self.head_dim)), None
        p = torch.softmax(torch.matmul(q, k.transpose(-2, -1)) * self.scale, dim=-1)
        out = torch.matmul(p, v).transpose(1, 2)  # [B, L, heads, head_dim]
        out = out.reshape(-1, out.size(1), self.heads * self.head_dim)
        return self.o(out), p


class Mlp(nn.Module):
    def __init__(self, d: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(d, hidden)
        self.fc2 = nn.Linear(hidden, d)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(silu(self.fc1(x)))


class DecoderLayer(nn.Module):
    def __init__(self, d: int, heads: int, mlp_hidden: int):
        super().__init__()
        self.ln1 = nn.LayerNorm(d, eps=LN_EPS)
        self.self_attn = Attention(d, heads)
        self.ln2 = nn.LayerNorm(d, eps=LN_EPS)
        self.cross_attn = Attention(d, heads)
        self.ln3 = nn.LayerNorm(d, eps=LN_EPS)
        self.mlp = Mlp(d, mlp_hidden)

    def forward(self, h: torch.Tensor, ctx: torch.Tensor,
                need_probs: bool = True) -> tuple[torch.Tensor, torch.Tensor | None]:
        x = self.ln1(h)
        a, p = self.self_attn(x, x, need_probs)
        h = h + a
        c, _ = self.cross_attn(self.ln2(h), ctx, need_probs)
        h = h + c
        h = h + self.mlp(self.ln3(h))
        return h, p


class Decoder(nn.Module):
    def __init__(self, action_dim: int, horizon: int, arch: FastWamArch):
        super().__init__()
        d = arch.d
        self.in_proj = nn.Linear(action_dim, d)
        self.pos_emb = nn.Parameter(torch.randn(horizon, d) * 0.1)
        self.time_fc1 = nn.Linear(1, d)
        self.time_fc2 = nn.Linear(d, d)
        self.layers = nn.ModuleList([DecoderLayer(d, arch.heads, arch.mlp_hidden) for _ in range(arch.layers)])
        self.norm = nn.LayerNorm(d, eps=LN_EPS)
        self.out = nn.Linear(d, action_dim)

    def forward(self, x: torch.Tensor, tau: torch.Tensor, ctx: torch.Tensor,
                need_probs: bool = True) -> tuple[torch.Tensor, torch.Tensor | None]:
        """x [B, H, A], tau [B, 1] (one flow time for the chunk) or [B, H, 1] (one per action),
        ctx [B, ctx, d] -> velocity [B, H, A], P [B, H, H] (or None)."""
        time = self.time_fc2(silu(self.time_fc1(tau)))
        h = self.in_proj(x) + self.pos_emb.unsqueeze(0) + (time.unsqueeze(1) if tau.dim() == 2 else time)
        probs = []
        for layer in self.layers:
            h, p = layer(h, ctx, need_probs)
            probs.append(p)  # [B, heads, H, H]
        v = self.out(self.norm(h))
        if not need_probs:
            return v, None
        # mean over layers and heads (every layer has the same number of heads)
        return v, torch.stack(probs, dim=1).mean(dim=(1, 2))


class FastWam(nn.Module):
    """FastWAM-style stand-in. forward(state, task, [image,] noise) -> (actions, features, attention, future_states)."""

    family = "fastwam"

    def __init__(self, num_tasks: int, arch: FastWamArch | None = None, state_dim: int = STATE_DIM,
                 action_dim: int = ACTION_DIM, horizon: int = FASTWAM_HORIZON):
        super().__init__()
        arch = arch or FastWamArch()
        assert arch.ctx >= 2 and 1 <= arch.attention_step <= arch.flow_steps
        self.arch = arch
        self.state_dim, self.action_dim, self.horizon, self.num_tasks = state_dim, action_dim, horizon, num_tasks
        d = arch.d
        self.enc = FastWamEncoder(state_dim, num_tasks, arch.enc_hidden, d, arch.image, arch.cnn)
        self.ctx_proj = nn.Linear(d, (arch.ctx - 1) * d)
        self.task_proj = nn.Linear(num_tasks, d)
        self.future_head = Mlp2(d, arch.enc_hidden, arch.future * state_dim)
        self.dec = Decoder(action_dim, horizon, arch)

    @property
    def feature_dim(self) -> int:
        return self.arch.d

    def encoder(self) -> Encoder:
        return Encoder(self.enc)

    def context(self, features: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        a = self.arch
        obs = self.ctx_proj(features).reshape(-1, a.ctx - 1, a.d)
        return torch.cat([obs, self.task_proj(task).unsqueeze(1)], dim=1)

    def future_states(self, features: torch.Tensor) -> torch.Tensor:
        return self.future_head(features).reshape(-1, self.arch.future, self.state_dim)

    def velocity(self, x: torch.Tensor, tau: torch.Tensor, ctx: torch.Tensor) -> torch.Tensor:
        """The decoder's velocity alone (training: no attention probabilities)."""
        return self.dec(x, tau, ctx, need_probs=False)[0]

    def forward(self, state: torch.Tensor, task: torch.Tensor, image_or_noise: torch.Tensor,
                noise: torch.Tensor | None = None):
        """forward(state, task, noise), or forward(state, task, image, noise) for an image model."""
        if self.arch.image:
            image = image_or_noise
        else:
            image, noise = None, image_or_noise
        features = self.enc(state, task, image)
        ctx = self.context(features, task)
        future = self.future_states(features)
        k_steps = self.arch.flow_steps
        x = noise
        ones = torch.ones_like(noise[:, 0, :1])  # [B, 1]
        attention = None
        for k in range(k_steps):
            tau = ones * (float(k) / float(k_steps))
            v, p = self.dec(x, tau, ctx)
            if k == self.arch.attention_step - 1:
                attention = p
            x = x + v / float(k_steps)
        return x, features, attention, future


class Mlp2(nn.Module):
    """fc2(SiLU(fc1(x))) with distinct in / hidden / out sizes (the future-state head)."""

    def __init__(self, i: int, hidden: int, o: int):
        super().__init__()
        self.fc1 = nn.Linear(i, hidden)
        self.fc2 = nn.Linear(hidden, o)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(silu(self.fc1(x)))


# --------------------------------------------------------------------------------------------
# Motus-style
# --------------------------------------------------------------------------------------------


class MotusEncoder(nn.Module):
    """features = tanh(fc2(ReLU(fc1(concat(state, task)))))."""

    def __init__(self, state_dim: int, num_tasks: int, enc_hidden: int, feature: int):
        super().__init__()
        self.fc1 = nn.Linear(state_dim + num_tasks, enc_hidden)
        self.fc2 = nn.Linear(enc_hidden, feature)

    def forward(self, state: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        x = torch.cat([state, task], dim=-1)
        return torch.tanh(self.fc2(torch.relu(self.fc1(x))))


class Motus(nn.Module):
    """Motus-style stand-in. forward(state, task) -> (actions, features, latent)."""

    family = "motus"

    def __init__(self, num_tasks: int, arch: MotusArch | None = None, state_dim: int = STATE_DIM,
                 action_dim: int = ACTION_DIM, horizon: int = MOTUS_HORIZON):
        super().__init__()
        arch = arch or MotusArch()
        self.arch = arch
        self.state_dim, self.action_dim, self.horizon, self.num_tasks = state_dim, action_dim, horizon, num_tasks
        self.enc = MotusEncoder(state_dim, num_tasks, arch.enc_hidden, arch.feature)
        self.to_latent = nn.Linear(arch.feature, arch.latent)
        self.init = nn.Linear(arch.feature, arch.gru_hidden)
        self.step_emb = nn.Parameter(torch.randn(horizon, arch.latent) * 0.1)
        self.gru = nn.GRU(arch.latent, arch.gru_hidden, num_layers=1, batch_first=True)
        self.head = nn.Linear(arch.gru_hidden, action_dim)

    @property
    def feature_dim(self) -> int:
        return self.arch.feature

    def forward(self, state: torch.Tensor, task: torch.Tensor):
        features = self.enc(state, task)
        latent = self.to_latent(features)
        h0 = torch.tanh(self.init(features)).unsqueeze(0)  # [1, B, gru_hidden]
        inp = latent.unsqueeze(1) + self.step_emb.unsqueeze(0)  # [B, H, latent]
        out, _ = self.gru(inp, h0)
        return self.head(out), features, latent


def build(family: str, num_tasks: int, arch: dict | None = None, horizon: int | None = None) -> nn.Module:
    """A fresh model of `family` with the default sizes overridden by `arch`."""
    arch = dict(arch or {})
    if family == "fastwam":
        return FastWam(num_tasks, FastWamArch(**arch), horizon=horizon or FASTWAM_HORIZON)
    if family == "motus":
        return Motus(num_tasks, MotusArch(**arch), horizon=horizon or MOTUS_HORIZON)
    raise ValueError(f"unknown family {family!r} (fastwam or motus)")
