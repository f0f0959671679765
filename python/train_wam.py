#!/usr/bin/env python3
"""Train a WAM-zoo stand-in (FastWAM-style or Motus-style) on LeRobot demonstrations and export it.

    .venv/bin/python python/train_wam.py --family fastwam --dataset runs/demos/clean \
        --dataset runs/demos/randomized --out zoo/fastwam-s --name fastwam-s --seed 0

Exports into --out: card.json, model.pt (TorchScript), model.onnx (opset 17, single file),
model.safetensors and, for fastwam, encoder.{pt,onnx,safetensors}. docs/ZOO.md is the contract.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

# Idle OpenMP workers sleep instead of spinning: on 2 cores shared with other jobs (Rust builds)
# spinning workers slow training down by an order of magnitude. Must precede `import torch`.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch import nn  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import wam_models  # noqa: E402
from wam_export import _atomic, export_model, image_side, sha256_file, write_json_atomic  # noqa: E402,F401

STD_FLOOR = 0.01


# --------------------------------------------------------------------------------------------
# Data
# --------------------------------------------------------------------------------------------

ROOT = Path(__file__).resolve().parent.parent
HOLDOUT_FRACTION = 0.05
# Default optimisation length per family, sized so the default command fits its wall-time budget
# on 2 CPU cores (fastwam ~20 min, motus ~8 min, export included); see python/README.md.
DEFAULT_STEPS = {"fastwam": 2000, "motus": 6000}
WARMUP_STEPS = 200
MIN_LR_FRACTION = 0.02
GRAD_CLIP = 1.0
WEIGHT_DECAY = 1e-4
# What --freeze-encoder keeps: the modules that make the features and read only them.
FROZEN_WITH_ENCODER = ("enc.", "future_head.")
# TempoBench actions: dx, dy, dz, dyaw are per-step deltas, the gripper an absolute opening target
# (docs/TEMPOBENCH.md). Past a demonstration's end a chunk target either repeats the last action
# (`--pad repeat`, what the shipped zoo was trained with) or stays (`--pad stay`: zero deltas and the
# last gripper value).
MOTION_DIMS = 4
PAD_MODES = ("repeat", "stay")


def _display_path(p: str) -> str:
    path = Path(p).resolve()
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return str(path)


class Samples:
    """Every frame of every episode of the datasets, normalised, as torch tensors.

    For a frame u: state s[u], the one-hot task, the action chunk a[u:u+H] (past the episode's end
    as `pad` says: the last action repeats, or zero motion with the last gripper value) and the
    future states s[u + 4 (j+1)] (the last state repeats).
    """

    def __init__(self, dirs: list[str], seed: int, pad: str = "repeat", image: int = 0,
                 chunk_dirs: list[str] | None = None, normalization: dict | None = None):
        if pad not in PAD_MODES:
            raise SystemExit(f"--pad {pad}: use one of {PAD_MODES}")
        self.pad = pad
        import lerobot

        chunk_dirs = chunk_dirs or []
        if chunk_dirs and image:
            raise SystemExit("--chunks: labelled-chunk datasets record states only; an image model cannot train on them")
        self.datasets = [lerobot.LeRobotDataset(d) for d in [*dirs, *chunk_dirs]]
        # Datasets from `tempo demos --dagger`: every episode is one labelled chunk, and only its
        # first frame (the state the model reached) is a training sample.
        is_chunks = [False] * len(dirs) + [True] * len(chunk_dirs)
        demos = [d for d, c in zip(self.datasets, is_chunks) if not c]
        for d in self.datasets:
            if d.state_dim != wam_models.STATE_DIM or d.action_dim != wam_models.ACTION_DIM:
                raise SystemExit(f"{d.root}: state/action sizes {d.state_dim}/{d.action_dim}, the zoo expects "
                                 f"{wam_models.STATE_DIM}/{wam_models.ACTION_DIM}")
        self.instructions, maps = lerobot.unify_instructions(self.datasets)
        if any(not np.array_equal(m, np.arange(len(m))) or len(m) != len(self.instructions) for m in maps):
            print("note: the datasets list different instructions (or orders); task indices remapped by string:")
            for d in self.datasets:
                print(f"  {d.root}: {d.instructions}")
        # Normalisation comes from the demonstrations alone, so labelled chunks leave it unchanged.
        # A given normalisation (a model's card, --freeze-encoder) replaces them.
        if normalization:
            self.state_stats, self.action_stats = normalization["state"], normalization["action"]
        else:
            self.state_stats = lerobot.pool_stats([d.stats[lerobot.STATE] for d in demos])
            self.action_stats = lerobot.pool_stats([d.stats[lerobot.ACTION] for d in demos])
        s_mean = np.asarray(self.state_stats["mean"], np.float32)
        s_scale = np.maximum(np.asarray(self.state_stats["std"], np.float32), STD_FLOOR)
        a_mean = np.asarray(self.action_stats["mean"], np.float32)
        a_scale = np.maximum(np.asarray(self.action_stats["std"], np.float32), STD_FLOOR)
        self.zero_motion = torch.from_numpy(((0.0 - a_mean) / a_scale)[:MOTION_DIMS].astype(np.float32))

        states, actions, tasks, ends, ep_rows, chunk_rows = [], [], [], [], [], []
        offset = 0
        for d, m, chunks in zip(self.datasets, maps, is_chunks):
            states.append((d.states - s_mean) / s_scale)
            actions.append((d.actions - a_mean) / a_scale)
            tasks.append(m[d.task_index])
            end = np.empty(d.num_frames, np.int64)
            for e in d.episodes:
                end[e.start:e.end] = offset + e.end
                if chunks:
                    chunk_rows.append(offset + e.start)
                else:
                    ep_rows.append((offset + e.start, offset + e.end))
            ends.append(end)
            offset += d.num_frames
        self.images = None
        if image:
            for d in self.datasets:
                if d.image_shape != (image, image, 3):
                    raise SystemExit(f"{d.root}: images {d.image_shape}, the model reads {image}x{image} RGB "
                                     f"(record them with `tempo demos --images`)")
            t_img = time.time()
            # uint8 [N, H, W, 3]; a batch becomes float [B, 3, H, W] in [0, 1].
            self.images = torch.from_numpy(np.concatenate([d.images() for d in self.datasets]))
            print(f"images: {len(self.images)} frames of {image}x{image} decoded in {time.time() - t_img:.1f} s")
        self.states = torch.from_numpy(np.concatenate(states).astype(np.float32))
        self.actions = torch.from_numpy(np.concatenate(actions).astype(np.float32))
        self.task = torch.from_numpy(np.concatenate(tasks))
        self.end = torch.from_numpy(np.concatenate(ends))
        self.num_tasks = len(self.instructions)
        self.frames = offset

        rng = np.random.default_rng(seed)
        order = rng.permutation(len(ep_rows))
        n_hold = max(1, int(round(HOLDOUT_FRACTION * len(ep_rows))))
        hold = set(order[:n_hold].tolist())
        self.episodes = len(ep_rows)
        self.heldout_episodes = n_hold
        rows = lambda keep: torch.from_numpy(np.concatenate(
            [np.arange(s, e) for i, (s, e) in enumerate(ep_rows) if (i in hold) == keep]).astype(np.int64))
        # Labelled chunks only ever train: the held-out set stays the demonstrations' (the same
        # episodes for the same seed and demonstrations, so held-out losses compare across runs).
        self.chunk_samples = len(chunk_rows)
        self.train_rows = torch.cat([rows(False), torch.tensor(chunk_rows, dtype=torch.int64)])
        self.heldout_rows = rows(True)

    def normalization(self) -> dict:
        return {"std_floor": STD_FLOOR,
                "state": {"mean": self.state_stats["mean"], "std": self.state_stats["std"]},
                "action": {"mean": self.action_stats["mean"], "std": self.action_stats["std"]}}

    def batch(self, u: torch.Tensor, horizon: int, future: int = 0) -> dict[str, torch.Tensor]:
        last = (self.end[u] - 1)[:, None]
        index = u[:, None] + torch.arange(horizon)[None, :]
        actions = self.actions[torch.minimum(index, last)]
        if self.pad == "stay":
            past = (index > last)[..., None]
            actions[..., :MOTION_DIMS] = torch.where(past, self.zero_motion, actions[..., :MOTION_DIMS])
        out = {
            "state": self.states[u],
            "task": torch.nn.functional.one_hot(self.task[u], self.num_tasks).to(torch.float32),
            "actions": actions,
        }
        if self.images is not None:
            out["image"] = self.images[u].permute(0, 3, 1, 2).to(torch.float32) / 255.0
        if future:
            fut = torch.minimum(u[:, None] + wam_models.FUTURE_STRIDE * torch.arange(1, future + 1)[None, :], last)
            out["future"] = self.states[fut]
        return out


# --------------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------------


def fastwam_loss(model: wam_models.FastWam, b: dict, gen: torch.Generator | None = None) -> torch.Tensor:
    a = b["actions"]
    noise = torch.randn(a.shape, generator=gen)
    tau = torch.rand(a.shape[0], 1, generator=gen)
    x_tau = (1.0 - tau[:, :, None]) * noise + tau[:, :, None] * a
    features = model.enc(b["state"], b["task"], b.get("image"))
    ctx = model.context(features, b["task"])
    max_d = model.arch.prefix_conditioning
    if max_d:
        # Training-time action conditioning: the first d ~ U{0..max_d} actions are committed, held
        # clean at flow time 1; the flow loss is on the others.
        d = torch.randint(0, max_d + 1, (a.shape[0], 1), generator=gen)
        held = torch.arange(a.shape[1])[None, :] < d  # [B, H]
        x_tau = torch.where(held[..., None], a, x_tau)
        times = torch.where(held, torch.ones_like(held, dtype=a.dtype), tau)[..., None]  # [B, H, 1]
        err = ((model.velocity(x_tau, times, ctx) - (a - noise)) ** 2).mean(dim=2)
        free = (~held).to(a.dtype)
        flow = (err * free).sum() / free.sum()
    else:
        v = model.velocity(x_tau, tau, ctx)
        flow = torch.mean((v - (a - noise)) ** 2)
    fut = torch.mean((model.future_states(features) - b["future"]) ** 2)
    return flow + 0.1 * fut


def motus_loss(model: wam_models.Motus, b: dict, gen: torch.Generator | None = None) -> torch.Tensor:
    return torch.mean((model(b["state"], b["task"])[0] - b["actions"]) ** 2)


def loss_fn(model, b, gen=None):
    return fastwam_loss(model, b, gen) if model.family == "fastwam" else motus_loss(model, b, gen)


def _batch_for(model, data: Samples, u: torch.Tensor) -> dict:
    return data.batch(u, model.horizon, model.arch.future if model.family == "fastwam" else 0)


@torch.no_grad()
def evaluate(model, data: Samples, rows: torch.Tensor, execution: int, max_action_rows: int = 2048,
             batch_size: int = 1024) -> tuple[float, float]:
    """(the training loss on `rows` with fixed noise, MSE of the model's actions over the first
    `execution` steps on at most max_action_rows of them), both on normalised actions."""
    model.eval()
    gen = torch.Generator().manual_seed(99)
    total, n = 0.0, 0
    for i in range(0, len(rows), batch_size):
        u = rows[i:i + batch_size]
        total += float(loss_fn(model, _batch_for(model, data, u), gen)) * len(u)
        n += len(u)
    sel = rows[torch.randperm(len(rows), generator=gen)[:max_action_rows]]
    err, m = 0.0, 0
    for i in range(0, len(sel), batch_size):
        u = sel[i:i + batch_size]
        b = _batch_for(model, data, u)
        if model.family == "fastwam":
            noise = torch.randn(b["actions"].shape, generator=gen)
            pred = model(b["state"], b["task"], *([b["image"]] if "image" in b else []), noise)[0]
        else:
            pred = model(b["state"], b["task"])[0]
        err += float(torch.mean((pred[:, :execution] - b["actions"][:, :execution]) ** 2)) * len(u)
        m += len(u)
    model.train()
    return total / max(n, 1), err / max(m, 1)


def ema_update(averaged: dict, model: nn.Module, decay: float) -> None:
    """averaged <- decay averaged + (1 - decay) weights, for every weight that trains: a frozen
    one stays exactly what it was (the average of a constant is not, in floating point)."""
    frozen = {name for name, p in model.named_parameters() if not p.requires_grad}
    with torch.no_grad():
        for k, v in model.state_dict().items():
            if k not in frozen:
                averaged[k].mul_(decay).add_(v, alpha=1.0 - decay)


def lr_at(step: int, steps: int, lr: float) -> float:
    """Linear warm-up, then cosine decay to MIN_LR_FRACTION * lr."""
    warm = min(WARMUP_STEPS, max(1, steps // 10))
    if step < warm:
        return lr * (step + 1) / warm
    t = (step - warm) / max(1, steps - warm)
    return lr * (MIN_LR_FRACTION + (1 - MIN_LR_FRACTION) * 0.5 * (1 + math.cos(math.pi * t)))


def _grow_tasks(own: dict, state: dict, old: list[str], new: list[str]) -> list[str]:
    """Widens the task one-hot inputs of `state` (a model of the `old` instructions) to `new`, which
    must start with `old`: the columns of the new tasks keep this model's fresh init. Returns the
    tensors widened."""
    if new[:len(old)] != old:
        raise SystemExit(f"--init: the model knows the instructions {old}; the datasets' instructions must start "
                         f"with them in that order to add tasks (they are {new})")
    extra = len(new) - len(old)
    grown = []
    for k, v in list(state.items()):
        w = own.get(k)
        if w is not None and w.ndim == 2 and v.ndim == 2 and w.shape[0] == v.shape[0] \
                and w.shape[1] == v.shape[1] + extra:
            # The one-hot is the last `num_tasks` inputs of every layer that reads it.
            state[k] = torch.cat([v, w[:, v.shape[1]:].detach().clone()], dim=1)
            grown.append(k)
    return grown


def _init_card(init_dir: str) -> dict:
    """The card of the model folder `init_dir`."""
    card_path = Path(init_dir) / "card.json"
    if not card_path.is_file():
        raise SystemExit(f"--init {init_dir}: no card.json there (expected a model folder written by this "
                         f"script, or a .safetensors file of its weights)")
    return json.loads(card_path.read_text())


def _init_normalization(init: str) -> dict:
    """The normalisation of --init: its card's, or what a failed export kept beside the weights."""
    if not Path(init).is_file():
        return _init_card(init)["normalization"]
    from safetensors import safe_open

    with safe_open(init, framework="pt") as f:
        kept = (f.metadata() or {}).get("normalization")
    if kept is None:
        raise SystemExit(f"--init {init}: the file records no normalisation; --freeze-encoder needs the model "
                         f"folder it came from")
    return json.loads(kept)


def _load_init(model: nn.Module, init_dir: str, family: str, instructions: list[str]) -> dict:
    """Loads the weights of the model folder `init_dir` (same family and sizes) into `model`, or
    of a safetensors file of its state_dict (what a failed export keeps, `unexported.safetensors`).
    A model folder may know fewer tasks than the datasets, listed first: see `_grow_tasks`."""
    from safetensors.torch import load_file

    if Path(init_dir).is_file():
        weights = Path(init_dir)
    else:
        card = _init_card(init_dir)
        if card.get("family") != family:
            raise SystemExit(f"--init {init_dir}: a {card.get('family')} model, not {family}")
        weights = Path(init_dir) / card["files"]["safetensors"]
    state = load_file(str(weights))
    own = model.state_dict()
    grown = []
    if not Path(init_dir).is_file() and card["instructions"] != instructions[:len(card["instructions"])]:
        raise SystemExit(f"--init {init_dir}: the model knows the instructions {card['instructions']}; the "
                         f"datasets' instructions must start with them in that order (they are {instructions})")
    if not Path(init_dir).is_file() and len(card["instructions"]) < len(instructions):
        grown = _grow_tasks(own, state, card["instructions"], instructions)
        print(f"init: {len(instructions) - len(card['instructions'])} new tasks; widened {grown}")
    # An image model may continue a state-only one: its image branch keeps its own init (the
    # branch's last layer is zero, so the model starts out computing what the state-only one did).
    new_branch = [k for k in own if k.startswith("enc.image.") and k not in state]
    missing = [k for k in own if k not in state and k not in new_branch]
    unexpected = [k for k in state if k not in own]
    bad = [k for k, v in state.items() if k in own and own[k].shape != v.shape]
    if missing or unexpected or bad:
        raise SystemExit(f"--init {init_dir}: its weights do not fit this architecture (missing {missing}, "
                         f"unexpected {unexpected}, other shapes {bad}); pass the same --arch-json it was trained with")
    model.load_state_dict(state, strict=not new_branch)
    if new_branch:
        print(f"init: the image branch ({len(new_branch)} tensors) is new; its last layer starts at zero")
    return {"model": _display_path(init_dir), "sha256": sha256_file(weights)}


def train(args) -> None:
    from tqdm import tqdm

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    t_load = time.time()
    arch = json.loads(Path(args.arch_json).read_text()) if args.arch_json and Path(args.arch_json).is_file() \
        else json.loads(args.arch_json or "{}")
    image = int(arch.get("image", 0)) if args.family == "fastwam" else 0
    if args.prefix_conditioning:
        arch["prefix_conditioning"] = args.prefix_conditioning
    # A frozen encoder reads states as its model was trained to: that model's normalisation.
    normalization = _init_normalization(args.init) if args.freeze_encoder else None
    data = Samples(args.dataset, args.seed, args.pad, image, args.chunks, normalization)
    print(f"data: {data.frames} frames, {data.episodes} episodes ({len(data.train_rows)} train frames, "
          f"{data.chunk_samples} of them labelled chunks; "
          f"{len(data.heldout_rows)} held-out frames in {data.heldout_episodes} episodes), "
          f"{data.num_tasks} tasks, loaded in {time.time() - t_load:.1f} s")

    torch.manual_seed(args.seed)
    model = wam_models.build(args.family, data.num_tasks, arch).train()
    init = None
    if args.init:
        init = _load_init(model, args.init, args.family, data.instructions)
        print(f"init: weights of {init['model']} (sha256 {init['sha256'][:16]}...)")
    n_params = sum(p.numel() for p in model.parameters())
    execution = wam_models.FASTWAM_EXECUTION if args.family == "fastwam" else wam_models.MOTUS_EXECUTION
    per_epoch = math.ceil(len(data.train_rows) / args.batch_size)
    if args.steps is not None:
        steps = args.steps
    elif args.epochs is not None:
        steps = int(round(args.epochs * per_epoch))
    else:
        steps = DEFAULT_STEPS[args.family]
    if steps < 0 or (steps == 0 and not init):
        raise SystemExit(f"--steps {steps}: train at least one step (0 only with --init, to export its weights)")
    print(f"model: {args.family} {model.arch.to_dict()}, {n_params} parameters; {steps} steps of "
          f"batch {args.batch_size} ({steps / per_epoch:.2f} epochs), lr {args.lr} (warm-up + cosine), "
          f"clip {GRAD_CLIP}, {args.threads} threads")

    if args.freeze_encoder:
        # The features (and the future states read from them) stay the init model's, so a monitor
        # trained on its features and its calibration carry over unchanged.
        for name, p in model.named_parameters():
            if name.startswith(FROZEN_WITH_ENCODER):
                p.requires_grad_(False)
        print(f"frozen: {', '.join(FROZEN_WITH_ENCODER)} (the features stay those of {args.init})")
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=args.lr,
                            weight_decay=WEIGHT_DECAY)
    perm_gen = torch.Generator().manual_seed(args.seed)
    perm = torch.randperm(len(data.train_rows), generator=perm_gen)
    pos = 0
    recent: list[float] = []
    ema = None
    # An exponential moving average of the weights (--ema), exported instead of the last weights.
    averaged = {k: v.detach().clone() for k, v in model.state_dict().items()} if args.ema > 0 else None
    t0 = time.time()
    bar = tqdm(range(steps), desc=f"train {args.name}", dynamic_ncols=True, mininterval=1.0)
    for step in bar:
        if pos + args.batch_size > len(perm):
            perm = torch.randperm(len(data.train_rows), generator=perm_gen)
            pos = 0
        u = data.train_rows[perm[pos:pos + args.batch_size]]
        pos += args.batch_size
        for g in opt.param_groups:
            g["lr"] = lr_at(step, steps, args.lr)
        loss = loss_fn(model, _batch_for(model, data, u))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), GRAD_CLIP)
        opt.step()
        if averaged is not None:
            ema_update(averaged, model, args.ema)
        value = loss.item()
        if not math.isfinite(value):
            raise SystemExit(f"training diverged at step {step} (loss {value}); try a lower --lr")
        recent.append(value)
        recent = recent[-100:]
        ema = value if ema is None else 0.98 * ema + 0.02 * value
        bar.set_postfix(loss=f"{ema:.4f}", lr=f"{opt.param_groups[0]['lr']:.2e}", refresh=False)
    bar.close()
    if averaged is not None:
        model.load_state_dict(averaged)
    seconds = time.time() - t0
    final_loss = float(np.mean(recent)) if recent else None
    t_eval = time.time()
    heldout_loss, heldout_action = evaluate(model, data, data.heldout_rows, execution)
    print(f"training: {seconds:.1f} s wall ({seconds / max(steps, 1) * 1000:.0f} ms/step); final train loss "
          f"{final_loss if final_loss is None else round(final_loss, 5)} (mean of the last {len(recent)} steps); "
          f"held-out loss {heldout_loss:.5f}; "
          f"held-out action MSE over the first {execution} steps {heldout_action:.5f} (normalised; "
          f"evaluated in {time.time() - t_eval:.1f} s)")

    training = {
        "datasets": [_display_path(d) for d in args.dataset],
        "chunk_datasets": [_display_path(d) for d in args.chunks],
        "chunk_samples": data.chunk_samples,
        "frames": data.frames,
        "train_frames": len(data.train_rows),
        "heldout_frames": len(data.heldout_rows),
        "episodes": data.episodes,
        "heldout_episodes": data.heldout_episodes,
        "seed": args.seed,
        "epochs": round(steps / per_epoch, 3),
        "steps": steps,
        "batch_size": args.batch_size,
        "lr": args.lr,
        "lr_schedule": f"linear warm-up {min(WARMUP_STEPS, max(1, steps // 10))} steps, cosine to {MIN_LR_FRACTION} x lr",
        "optimizer": f"AdamW (weight decay {WEIGHT_DECAY}), grad-norm clip {GRAD_CLIP}",
        "threads": args.threads,
        "seconds": round(seconds, 1),
        "final_loss": final_loss,
        "heldout_loss": heldout_loss,
        "heldout_action_mse": heldout_action,
        "heldout_action_steps": execution,
        "torch": torch.__version__.split("+")[0],
        "pad": args.pad,
        "weights_ema": args.ema,
    }
    if args.freeze_encoder:
        training["frozen"] = list(FROZEN_WITH_ENCODER)
    if init:
        training["init"] = init
    t_exp = time.time()
    try:
        export_model(model, args.out, name=args.name, instructions=data.instructions,
                     normalization=data.normalization(), training=training)
    except Exception as e:
        # Keep what training produced: a failed export must not cost the training run.
        from safetensors.torch import save_file

        keep = Path(args.out) / "unexported.safetensors"
        tensors = {k: v.detach().contiguous().clone() for k, v in model.state_dict().items()}
        meta = {"normalization": json.dumps(data.normalization())}
        _atomic(keep, lambda p: save_file(tensors, str(p), metadata=meta))
        raise SystemExit(f"export failed: {e}\nthe trained weights are kept in {keep}: once the cause is "
                         f"fixed, export them with the same command and `--init {keep} --steps 0`") from e
    (Path(args.out) / "unexported.safetensors").unlink(missing_ok=True)
    out = Path(args.out)
    size = sum(p.stat().st_size for p in out.iterdir() if p.is_file())
    print(f"exported to {out} ({size / 1e6:.2f} MB) in {time.time() - t_exp:.1f} s; "
          f"total wall time {time.time() - t_load:.1f} s")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--family", choices=["fastwam", "motus"], required=True)
    ap.add_argument("--dataset", action="append", required=True, help="LeRobot dataset folder (repeatable)")
    ap.add_argument("--chunks", action="append", default=[],
                    help="a dataset of labelled chunks from `tempo demos --dagger` (repeatable): only each "
                         "episode's first frame trains, with the expert's chunk as its target")
    ap.add_argument("--out", required=True, help="output folder (card.json and weight files)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--epochs", type=float, default=None, help="train this many passes over the training frames")
    ap.add_argument("--steps", type=int, default=None,
                    help=f"optimizer steps (overrides --epochs; default {DEFAULT_STEPS})")
    ap.add_argument("--batch-size", type=int, default=256)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--name", default=None, help="model name in the card (default: the --out folder's name)")
    ap.add_argument("--arch-json", default=None, help="JSON object (or a file holding one) overriding arch sizes")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--pad", choices=PAD_MODES, default="repeat",
                    help="chunk targets past a demonstration's end: repeat the last action, or stay (zero motion)")
    ap.add_argument("--ema", type=float, default=0.0,
                    help="export an exponential moving average of the weights with this decay (e.g. 0.999; 0: off)")
    ap.add_argument("--init", default=None,
                    help="start from the weights of this model folder (same family and sizes) instead of a seeded init")
    ap.add_argument("--prefix-conditioning", type=int, default=0, metavar="D",
                    help="fastwam: train to continue up to D committed actions (training-time action conditioning "
                         "for the overlapped mode, docs/OVERLAP.md); 0: off")
    ap.add_argument("--freeze-encoder", action="store_true",
                    help="keep the --init model's encoder, future head and normalisation: its features, and so "
                         "the monitors trained on them, stay valid")
    args = ap.parse_args(argv)
    args.name = args.name or Path(args.out).resolve().name
    if args.prefix_conditioning < 0 or (args.prefix_conditioning and args.family != "fastwam"):
        ap.error(f"--prefix-conditioning {args.prefix_conditioning}: a count >= 0, for the fastwam family only")
    if args.freeze_encoder and not args.init:
        ap.error("--freeze-encoder: give --init a model folder, whose encoder and normalisation are kept")
    if not 0.0 <= args.ema < 1.0:
        ap.error(f"--ema {args.ema}: a decay in [0, 1) (0 turns the average off)")
    for flag, dirs in (("--dataset", args.dataset), ("--chunks", args.chunks)):
        for d in dirs:
            if not (Path(d) / "meta" / "info.json").is_file():
                ap.error(f"{flag} {d}: no meta/info.json there (expected a LeRobot dataset folder)")
    train(args)


if __name__ == "__main__":
    main()
