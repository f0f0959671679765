#!/usr/bin/env python3
"""Conformance fixtures for the Rust runtimes (tch, ort, burn): tiny random-init models.

    .venv/bin/python python/make_fixtures.py

Writes tempo-backends/tests/fixtures/{fastwam,fastwam-image,motus}/: card.json, every weight file (through the
same export function as python/train_wam.py) and io.json, the inputs of one batch of 3 and the
outputs PyTorch computes for them in float32:

    {"model":   {"inputs": {name: {"shape": [...], "data": [flat]}}, "outputs": {...}},
     "encoder": {...}}                                   (encoder for fastwam only)
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # see train_wam.py

import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import train_wam  # noqa: E402
import wam_models  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SEED = 7
BATCH = 3
INSTRUCTIONS = ["fixture task zero", "fixture task one", "fixture task two"]
TINY = {
    "fastwam": dict(d=32, heads=4, layers=2, ctx=3, enc_hidden=48, mlp_hidden=64, flow_steps=5,
                    attention_step=3, future=4),
    "motus": dict(enc_hidden=40, feature=24, latent=8, gru_hidden=16),
}
# Fixture folder -> (family, arch). The image fixture reads 32x32 images (2x2 after the CNN, so
# the flatten order is checked) and has its own (non-zero) image head.
FIXTURES = {
    "fastwam": ("fastwam", TINY["fastwam"]),
    "fastwam-image": ("fastwam", dict(TINY["fastwam"], d=16, heads=2, layers=1, enc_hidden=24, mlp_hidden=32,
                                      image=32, cnn=4)),
    "motus": ("motus", TINY["motus"]),
}
QK_SCALE = 3.0
HORIZON = {"fastwam": 32, "motus": 16}
EXECUTION = {"fastwam": 24, "motus": 16}


def tensor_json(t: torch.Tensor) -> dict:
    a = t.detach().to(torch.float32).contiguous().numpy()
    # str(np.float32) is the shortest text that parses back to the same f32.
    return {"shape": list(a.shape), "data": [float(str(v)) for v in a.reshape(-1)]}


def io_block(module, inputs: tuple[torch.Tensor, ...], input_names, output_names) -> dict:
    with torch.no_grad():
        outs = module(*inputs)
    outs = outs if isinstance(outs, tuple) else (outs,)
    return {
        "inputs": {n: tensor_json(t) for n, t in zip(input_names, inputs)},
        "outputs": {n: tensor_json(t) for n, t in zip(output_names, outs)},
    }


def make(fixture: str, out_dir: Path) -> None:
    family, arch = FIXTURES[fixture]
    torch.manual_seed(SEED)
    model = wam_models.build(family, len(INSTRUCTIONS), arch, horizon=HORIZON[family]).eval()
    side = train_wam.image_side(model)
    if side:
        # The image head starts at zero for training (wam_models.ImageEncoder); a fixture needs it live.
        with torch.no_grad():
            model.enc.image.fc.weight.normal_(0.0, 0.05)
            model.enc.image.fc.bias.normal_(0.0, 0.05)
    if family == "fastwam":
        # Sharper attention than PyTorch's default init gives (near-uniform probabilities would
        # make the `attention` output a weak check): scale the query and key projections.
        with torch.no_grad():
            for name, p in model.named_parameters():
                if name.endswith(("attn.q.weight", "attn.k.weight")):
                    p.mul_(QK_SCALE)
    norm = {
        "std_floor": train_wam.STD_FLOOR,
        "state": {"mean": [0.0] * model.state_dim, "std": [1.0] * model.state_dim},
        "action": {"mean": [0.0] * model.action_dim, "std": [1.0] * model.action_dim},
    }
    training = {"datasets": [], "frames": 0, "seed": SEED, "epochs": 0, "steps": 0, "batch_size": 0,
                "lr": 0.0, "seconds": 0.0, "final_loss": 0.0, "torch": torch.__version__.split("+")[0],
                "note": "random initialisation (no training): a conformance fixture, see python/make_fixtures.py"}
    card = train_wam.export_model(model, out_dir, name=f"{fixture}-fixture", instructions=INSTRUCTIONS,
                                  normalization=norm, training=training, default_execution=EXECUTION[family])

    # The batch: three different normal states, one-hot tasks 0, 1, 2, normal noise.
    gen = torch.Generator().manual_seed(SEED + 1)
    state = torch.randn(BATCH, model.state_dim, generator=gen)
    task = torch.eye(len(INSTRUCTIONS))[torch.arange(BATCH) % len(INSTRUCTIONS)]
    obs: tuple[torch.Tensor, ...] = (state, task)
    if side:
        obs = (state, task, torch.rand(BATCH, 3, side, side, generator=gen))
    inputs = obs
    if family == "fastwam":
        inputs = obs + (torch.randn(BATCH, model.horizon, model.action_dim, generator=gen),)
    io = {"model": io_block(model, inputs, card["inputs"], card["outputs"])}
    if family == "fastwam":
        enc = card["encoder"]
        io["encoder"] = io_block(model.encoder().eval(), obs, enc["inputs"], enc["outputs"])
    train_wam.write_json_atomic(out_dir / "io.json", io)

    verify(out_dir)
    size = sum(p.stat().st_size for p in out_dir.iterdir() if p.is_file())
    print(f"{family}: wrote {out_dir.relative_to(ROOT) if out_dir.is_relative_to(ROOT) else out_dir} "
          f"({size / 1024:.0f} KiB)")
    if size > 1_000_000:
        raise SystemExit(f"{out_dir}: fixture is {size} bytes, over the 1 MB budget")


def verify(out_dir: Path, tol: float = 1e-5) -> None:
    """The TorchScript and ONNX files reproduce io.json (batch 3 and each sample alone)."""
    import json

    import onnxruntime as ort

    card = json.loads((out_dir / "card.json").read_text())
    io = json.loads((out_dir / "io.json").read_text())
    parts = [("model", card["files"], card["inputs"], card["outputs"])]
    if "encoder" in card:
        e = card["encoder"]
        parts.append(("encoder", e["files"], e["inputs"], e["outputs"]))
    for part, files, in_names, out_names in parts:
        blk = io[part]
        arrays = {n: np.asarray(blk["inputs"][n]["data"], np.float32).reshape(blk["inputs"][n]["shape"]) for n in in_names}
        want = [np.asarray(blk["outputs"][n]["data"], np.float32).reshape(blk["outputs"][n]["shape"]) for n in out_names]
        ts = torch.jit.load(str(out_dir / files["torchscript"]))
        sess = ort.InferenceSession(str(out_dir / files["onnx"]), providers=["CPUExecutionProvider"])
        for rows in [slice(0, BATCH)] + [slice(i, i + 1) for i in range(BATCH)]:
            feed = {n: a[rows] for n, a in arrays.items()}
            with torch.no_grad():
                got_ts = ts(*[torch.from_numpy(np.ascontiguousarray(feed[n])) for n in in_names])
            got_ts = got_ts if isinstance(got_ts, tuple) else (got_ts,)
            got_ort = sess.run(out_names, feed)
            for name, w, a, b in zip(out_names, want, got_ts, got_ort):
                for runtime, g in (("torchscript", a.numpy()), ("onnx", b)):
                    d = float(np.abs(g - w[rows]).max())
                    if d > tol:
                        raise SystemExit(f"{out_dir.name}/{part}: {runtime} output {name} rows {rows} differ by {d:.3g}")
        print(f"  {out_dir.name}/{part}: torchscript and onnx reproduce io.json within {tol:g}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(ROOT / "tempo-backends/tests/fixtures"), help="fixture root")
    ap.add_argument("--fixture", choices=list(FIXTURES), action="append", help="default: all")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    for fixture in args.fixture or list(FIXTURES):
        make(fixture, Path(args.out) / fixture)


if __name__ == "__main__":
    main()
