#!/usr/bin/env python3
"""Conformance fixtures of the RPM monitor for the Rust runtimes (burn, tch, ort): tiny random-init
monitors, one per core.

    .venv/bin/python python/make_monitor_fixtures.py

Writes tempo-backends/tests/fixtures/rpm/ (gru core) and tempo-backends/tests/fixtures/rpm-lstm/
(lstm core): monitor.json (docs/MONITOR.md), rpm.safetensors (PyTorch random init, seed 11),
rpm_step.pt and rpm_step.onnx (written and checked by python/export_monitor.py's export code, which
also records them in monitor.json) and io.json, three episodes run autoregressively in float32:

    {"episodes": [{"task": k,
                   "decisions": [{"features": [F], "slice": [n_t * A, row-major], "n_t": n,
                                  "t": i, "label": y}, ...],
                   "v": [v_t per decision]}, ...]}

At decision 0 first = 1 (v_prev ignored) and the state is zeros; after it first = 0, v_prev is the
previous decision's v and the state is the previous state_next. label = (u + n_t) / T_ep with u
the actions run before the decision (every slice runs whole) and T_ep the sum of the episode's
n_t; the runtimes do not use it. Finally each folder is checked: rpm_step.pt (torch.jit.load) and
rpm_step.onnx (onnxruntime) reproduce io.json's v within 1e-5, decision by decision.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # see train_wam.py

import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import export_monitor  # noqa: E402
from rpm_model import INPUT_NAMES, OUTPUT_NAMES, Rpm, RpmConfig  # noqa: E402
from train_wam import _atomic, sha256_file, write_json_atomic  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SEED = 11
SMALL = dict(feature_dim=12, d=16, hh=16, n_max=32, t_max=64, tasks=3, action_dim=5)
FIXTURES = {"gru": ("rpm", "rpm-fixture"), "lstm": ("rpm-lstm", "rpm-lstm-fixture")}
INSTRUCTIONS = ["fixture task zero", "fixture task one", "fixture task two"]
# (task, n_t per decision): 6, 8 and 9 decisions; n_t within 1..=10, 10, 7, 3 and 1 included.
EPISODES = [
    (0, [10, 7, 3, 1, 5, 2]),
    (2, [1, 3, 7, 10, 4, 8, 6, 2]),
    (1, [3, 1, 10, 7, 9, 2, 5, 1, 4]),
]
MAX_BYTES = 300_000
TOL = 1e-5


def f32_list(a) -> list[float]:
    # str(np.float32) is the shortest text that parses back to the same f32.
    return [float(str(np.float32(v))) for v in np.asarray(a, np.float32).reshape(-1)]


def card_for(cfg: RpmConfig, name: str, n_params: int, safetensors_sha: str) -> dict:
    return {
        "format": export_monitor.CARD_FORMAT,
        "name": name,
        "config": cfg.to_dict(),
        "parameters": n_params,
        "instructions": list(INSTRUCTIONS),
        # Random features, no backbone behind them: "shared" with no model card to point at.
        "features": {"source": "shared", "model": "none", "model_card_sha256": "", "encoder": ""},
        "n_p": 10,
        # No rpm.bpk: the burn record is written by the Rust side (tempo monitor train).
        "files": {"safetensors": "rpm.safetensors"},
        "sha256": {"rpm.safetensors": safetensors_sha},
        "training": {"datasets": [], "seed": SEED, "epochs": 0, "teacher_forcing": 0.5, "smooth": 0.1,
                     "hcr": 0.05, "hcr_p": 0.3, "lr": 0.0, "batch_size": 0, "seconds": 0.0,
                     "train_loss": 0.0, "heldout_loss": 0.0, "heldout_corr": 0.0,
                     "note": "random initialisation (no training): a conformance fixture, "
                             "see python/make_monitor_fixtures.py"},
    }


def make(core: str, out_dir: Path) -> None:
    from safetensors.torch import save_file

    out_dir.mkdir(parents=True, exist_ok=True)
    folder, name = FIXTURES[core]
    cfg = RpmConfig(**SMALL, core=core)
    torch.manual_seed(SEED)
    model = Rpm(cfg).eval()
    tensors = {k: v.detach().to(torch.float32).contiguous().clone() for k, v in model.state_dict().items()}
    st_path = out_dir / "rpm.safetensors"
    _atomic(st_path, lambda p: save_file(tensors, str(p), metadata={"format": "pt"}))
    n_params = sum(p.numel() for p in model.parameters())
    write_json_atomic(out_dir / "monitor.json", card_for(cfg, name, n_params, sha256_file(st_path)))
    for stale in ("io.json", export_monitor.TORCHSCRIPT_FILE, export_monitor.ONNX_FILE):
        (out_dir / stale).unlink(missing_ok=True)

    # The export proper: the same code as python/export_monitor.py --monitor out_dir.
    _, diffs = export_monitor.export_monitor(out_dir)

    # io.json: the literal reference (Rpm.episode) over the rounded inputs.
    gen = torch.Generator().manual_seed(SEED + 1)
    episodes = []
    for task, lengths in EPISODES:
        feats = [torch.tensor(f32_list(torch.randn(cfg.feature_dim, generator=gen))) for _ in lengths]
        slices = [torch.tensor(f32_list(torch.rand(n, cfg.action_dim, generator=gen) * 2.0 - 1.0)).reshape(n, -1)
                  for n in lengths]
        vs = model.episode(feats, slices, task)
        t_ep = sum(lengths)
        decisions, u = [], 0
        for i, (f, s, n) in enumerate(zip(feats, slices, lengths)):
            decisions.append({"features": f32_list(f), "slice": f32_list(s), "n_t": n, "t": i,
                              "label": float(str(np.float32((u + n) / t_ep)))})
            u += n
        episodes.append({"task": task, "decisions": decisions, "v": f32_list(vs)})
    write_json_atomic(out_dir / "io.json", {"episodes": episodes})

    measured = verify(out_dir)
    size = sum(p.stat().st_size for p in out_dir.iterdir() if p.is_file())
    rel = out_dir.relative_to(ROOT) if out_dir.is_relative_to(ROOT) else out_dir
    all_v = [v for e in episodes for v in e["v"]]
    print(f"{core}: wrote {rel} ({size / 1024:.0f} KiB; {n_params} parameters; v in "
          f"[{min(all_v):.4f}, {max(all_v):.4f}]); export check vs eager: torchscript "
          f"{diffs['torchscript']:.2g}, onnx {diffs['onnx']:.2g}; io.json replay: torchscript "
          f"{measured['torchscript']:.2g}, onnx {measured['onnx']:.2g}")
    if size > MAX_BYTES:
        raise SystemExit(f"{out_dir}: fixture is {size} bytes, over the {MAX_BYTES} byte budget")


def verify(out_dir: Path, tol: float = TOL) -> dict[str, float]:
    """rpm_step.pt and rpm_step.onnx reproduce io.json's v decision by decision, each runtime
    carrying its own state_next and v. Also checks the card's sha256. Returns the max abs diffs."""
    import onnxruntime as ort

    card = json.loads((out_dir / "monitor.json").read_text())
    for f, want in card["sha256"].items():
        if sha256_file(out_dir / f) != want:
            raise SystemExit(f"{out_dir / f}: sha256 differs from monitor.json")
    cfg = RpmConfig.from_dict(card["config"])
    io = json.loads((out_dir / "io.json").read_text())
    ts = torch.jit.load(str(out_dir / card["files"]["torchscript"]))
    sess = ort.InferenceSession(str(out_dir / card["files"]["onnx"]), providers=["CPUExecutionProvider"])

    def run_ts(x):
        with torch.no_grad():
            v, s = ts(*[torch.from_numpy(a) for a in x])
        return v.numpy(), s.numpy()

    def run_ort(x):
        return tuple(sess.run(OUTPUT_NAMES, dict(zip(INPUT_NAMES, x))))

    worst = {}
    for runtime, run in (("torchscript", run_ts), ("onnx", run_ort)):
        worst[runtime] = 0.0
        for e, ep in enumerate(io["episodes"]):
            task = np.zeros((1, cfg.tasks), np.float32)
            task[0, ep["task"]] = 1.0
            state = np.zeros((1, cfg.state_dim), np.float32)
            v_prev = np.zeros((1, 1), np.float32)
            for i, (dec, want) in enumerate(zip(ep["decisions"], ep["v"])):
                x = (np.asarray(dec["features"], np.float32).reshape(1, cfg.feature_dim),
                     np.asarray(dec["slice"], np.float32).reshape(1, dec["n_t"], cfg.action_dim),
                     np.full((1, 1), 1.0 if i == 0 else 0.0, np.float32), v_prev,
                     np.asarray([dec["t"]], np.float32), task, state)
                v, state = run(x)
                d = abs(float(v[0, 0]) - want)
                worst[runtime] = max(worst[runtime], d)
                if d > tol:
                    raise SystemExit(f"{out_dir.name}: {runtime} episode {e} decision {i}: v {float(v[0, 0])}, "
                                     f"io.json {want} (diff {d:.3g})")
                v_prev = np.asarray(v, np.float32).reshape(1, 1)
    print(f"  {out_dir.name}: torchscript and onnx reproduce io.json within {tol:g} "
          f"(max abs diff torchscript {worst['torchscript']:.2g}, onnx {worst['onnx']:.2g})")
    return worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(ROOT / "tempo-backends/tests/fixtures"), help="fixture root")
    ap.add_argument("--core", choices=list(FIXTURES), action="append", help="default: both")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    for core in args.core or list(FIXTURES):
        make(core, Path(args.out) / FIXTURES[core][0])


if __name__ == "__main__":
    main()
