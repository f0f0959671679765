"""The recurrent progress monitor (RPM) in PyTorch: the rebuild of the network trained in burn.

docs/MONITOR.md is the contract: the module tree below spells the safetensors keys exactly
(`obs.fc1.weight`, `act_gru.weight_ih_l0`, `len_emb.weight`, `e0`, `v.fc1.*`, `pos_emb.weight`,
`core.weight_ih`, `task_emb.weight`, `head.fc1.*`, ...); do not rename submodules.

* `Rpm(config)`: the parameters and a literal, eager reference of one decision
  (`Rpm.decide`, Python ints and branches, as the equations in MONITOR.md read) and of a whole
  episode run autoregressively (`Rpm.episode`).
* `RpmStep(config)`: the same module tree (a subclass, so its state_dict keys are the same and
  `load_state_dict(safetensors)` is strict), whose `forward(features, slice, first, v_prev, t, task,
  state) -> (v, state_next)` is the one-decision step graph that TorchScript and ONNX export.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import torch
from torch import nn

CORES = ("gru", "lstm")


@dataclass(frozen=True)
class RpmConfig:
    feature_dim: int
    d: int
    hh: int
    n_max: int = 32
    t_max: int = 64
    tasks: int = 1
    action_dim: int = 5
    core: str = "gru"

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name != "core":
                v = getattr(self, f.name)
                if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                    raise ValueError(f"RpmConfig.{f.name} = {v!r}: a positive integer is needed")
        if self.core not in CORES:
            raise ValueError(f"RpmConfig.core = {self.core!r}: one of {CORES}")

    @staticmethod
    def paper(feature_dim: int, tasks: int, action_dim: int = 5) -> "RpmConfig":
        return RpmConfig(feature_dim, d=352, hh=704, n_max=32, t_max=64, tasks=tasks, action_dim=action_dim)

    @staticmethod
    def small(feature_dim: int, tasks: int, action_dim: int = 5) -> "RpmConfig":
        return RpmConfig(feature_dim, d=32, hh=32, n_max=32, t_max=64, tasks=tasks, action_dim=action_dim)

    @staticmethod
    def from_dict(obj: dict) -> "RpmConfig":
        """From a monitor card's "config" (every field required, no unknown field)."""
        names = [f.name for f in fields(RpmConfig)]
        missing = [n for n in names if n not in obj]
        unknown = [k for k in obj if k not in names]
        if missing or unknown:
            raise ValueError(f"monitor config: missing fields {missing}, unknown fields {unknown} "
                             f"(expected exactly {names})")
        return RpmConfig(**{n: obj[n] for n in names})

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def state_dim(self) -> int:
        """S: d for gru, 2d for lstm (concat(h, c))."""
        return self.d if self.core == "gru" else 2 * self.d


class Mlp(nn.Module):
    """fc2(ReLU(fc1(x)))."""

    def __init__(self, n_in: int, n_hidden: int, n_out: int):
        super().__init__()
        self.fc1 = nn.Linear(n_in, n_hidden)
        self.fc2 = nn.Linear(n_hidden, n_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(torch.relu(self.fc1(x)))


class Rpm(nn.Module):
    __jit_unused_properties__ = ["state_dim"]

    def __init__(self, config: RpmConfig | dict):
        super().__init__()
        cfg = config if isinstance(config, RpmConfig) else RpmConfig.from_dict(config)
        self.config = cfg
        d = cfg.d
        # Plain ints / bool (TorchScript constants).
        self.d = d
        self.n_max = cfg.n_max
        self.t_max = cfg.t_max
        self.is_lstm = cfg.core == "lstm"

        self.obs = Mlp(cfg.feature_dim, d, d)
        self.act_gru = nn.GRU(cfg.action_dim, d, num_layers=1, batch_first=True)
        self.len_emb = nn.Embedding(cfg.n_max + 1, d)
        self.e0 = nn.Parameter(torch.randn(d))  # N(0, 1), as nn.Embedding rows
        self.v = Mlp(1, d, d)
        self.pos_emb = nn.Embedding(cfg.t_max, d)
        self.core = nn.LSTMCell(d, d) if self.is_lstm else nn.GRUCell(d, d)
        self.task_emb = nn.Embedding(cfg.tasks, d)
        self.head = Mlp(3 * d, cfg.hh, 1)

    @property
    def state_dim(self) -> int:
        return self.config.state_dim

    def zero_state(self) -> torch.Tensor:
        return torch.zeros(1, self.state_dim)

    # ---- literal reference (eager only) ------------------------------------------------------

    @torch.no_grad()
    def decide(self, features: torch.Tensor, slice_: torch.Tensor, v_prev: float | None, t: int, task: int,
               state: torch.Tensor | None) -> tuple[float, torch.Tensor]:
        """One decision as MONITOR.md's equations read. features [F], slice_ [n_t, A],
        v_prev None at the first decision, state None (zeros) at the first decision or [S].
        Returns (v_t, state_next [S])."""
        d = self.d
        n_t = int(slice_.shape[0])
        if not 1 <= n_t <= self.n_max:
            raise ValueError(f"n_t = {n_t}: expected 1..={self.n_max}")
        z_o = self.obs(features[None])[0]
        out, _ = self.act_gru(slice_[None])                      # h0 = 0
        z_a = out[0, n_t - 1] + self.len_emb.weight[n_t]
        z_v = self.e0 if v_prev is None else self.v(torch.tensor([[float(v_prev)]]))[0]
        p_t = self.pos_emb.weight[min(t, self.t_max - 1)]
        z = (z_o + z_a + z_v + p_t)[None]
        s = torch.zeros(self.state_dim) if state is None else state.reshape(self.state_dim)
        if self.is_lstm:
            h, c = self.core(z, (s[None, :d], s[None, d:]))
            h_t, s_next = h[0], torch.cat([h[0], c[0]])
        else:
            h_t = self.core(z, s[None])[0]
            s_next = h_t
        z_g = self.task_emb.weight[task]
        v = torch.sigmoid(self.head(torch.cat([z_o, h_t, z_g])[None]))[0, 0]
        return float(v), s_next

    def episode(self, features: list[torch.Tensor], slices: list[torch.Tensor], task: int) -> list[float]:
        """v_t for each decision of one episode, autoregressive (v_prev = the previous estimate)."""
        vs: list[float] = []
        state = None
        for t, (f, s) in enumerate(zip(features, slices)):
            v, state = self.decide(f, s, vs[-1] if vs else None, t, task, state)
            vs.append(v)
        return vs


class RpmStep(Rpm):
    """The one-decision step graph (MONITOR.md), batch 1.

    features [1, F], slice [1, n_t, A] (n_t dynamic: slice.shape[1]), first [1, 1], v_prev [1, 1],
    t [1] (f32 decision index), task [1, T] one-hot, state [1, S]  ->  v [1, 1], state_next [1, S].
    """

    def forward(self, features: torch.Tensor, slice: torch.Tensor, first: torch.Tensor, v_prev: torch.Tensor,
                t: torch.Tensor, task: torch.Tensor, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z_o = self.obs(features)                                          # [1, d]
        _, h_n = self.act_gru(slice)                                      # h0 = 0; h_n [1, 1, d]
        # n_t = slice.shape[1]; under tracing the size is a graph value, so n_t stays dynamic.
        n_t = torch._shape_as_tensor(slice)[1:2].long()                   # [1]
        z_a = h_n[0] + self.len_emb(n_t)                                  # [1, d]
        z_v = first * self.e0 + (1.0 - first) * self.v(v_prev)           # [1, d]
        # min(t, t_max - 1), clamped in float before the cast (also clamps t < 0 to 0).
        t_idx = torch.clamp(t, 0.0, float(self.t_max - 1)).long()          # [1]
        z = z_o + z_a + z_v + self.pos_emb(t_idx)
        d = self.d
        if self.is_lstm:
            h, c = self.core(z, (state[:, :d], state[:, d:]))
            state_next = torch.cat([h, c], dim=1)
        else:
            h = self.core(z, state)
            state_next = h
        z_g = task @ self.task_emb.weight                                 # [1, d]
        v = torch.sigmoid(self.head(torch.cat([z_o, h, z_g], dim=1)))     # [1, 1]
        return v, state_next


def step_inputs(cfg: RpmConfig, n_t: int, gen: torch.Generator, *, first: bool = False, t: float = 0.0,
                task: int = 0) -> tuple[torch.Tensor, ...]:
    """Random step-graph inputs: normal features and state, uniform[-1, 1] slice and v_prev."""
    features = torch.randn(1, cfg.feature_dim, generator=gen)
    slice_ = torch.rand(1, n_t, cfg.action_dim, generator=gen) * 2.0 - 1.0
    v_prev = torch.rand(1, 1, generator=gen)
    one_hot = torch.zeros(1, cfg.tasks)
    one_hot[0, task % cfg.tasks] = 1.0
    state = torch.zeros(1, cfg.state_dim) if first else torch.randn(1, cfg.state_dim, generator=gen) * 0.5
    return (features, slice_, torch.full((1, 1), 1.0 if first else 0.0), v_prev, torch.tensor([float(t)]),
            one_hot, state)


INPUT_NAMES = ["features", "slice", "first", "v_prev", "t", "task", "state"]
OUTPUT_NAMES = ["v", "state_next"]
