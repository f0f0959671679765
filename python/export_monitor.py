#!/usr/bin/env python3
"""Export a trained RPM monitor folder for libtorch and ONNX Runtime (docs/MONITOR.md).

    .venv/bin/python python/export_monitor.py --monitor runs/monitors/rpm-fastwam-s

Reads DIR/monitor.json (the monitor card) and its safetensors weights (card "files.safetensors",
default rpm.safetensors; PyTorch names and layout, as `tempo monitor train` writes them), rebuilds
the network in PyTorch (python/rpm_model.py) and loads the weights strictly. Writes the
one-decision step graph as DIR/rpm_step.pt (TorchScript) and DIR/rpm_step.onnx (ONNX opset 17,
single file, dynamic axis 1 of `slice`), checks both against eager PyTorch (and eager PyTorch
against the literal equations) within 1e-5 for several n_t, t, first and task values, then adds
"torchscript" / "onnx" to the card's "files" and their sha256 to "sha256", leaving every other
field as it was (monitor.json is replaced atomically, last).

It also writes the reduced-precision step graphs (python/quantize_monitor.py; `--precisions`,
default both): DIR/rpm_step_int8.onnx (card "files.onnx_int8", ONNX Runtime's dynamic int8
quantisation) and DIR/rpm_step_bf16.pt (card "files.torchscript_bf16", libtorch in bfloat16), each
checked against fp32 over autoregressive episodes within its tolerance on v (2e-2).
`--variants-only` writes only those, from the folder's existing fp32 ONNX graph (hash-checked),
leaving rpm_step.pt / rpm_step.onnx as they are. The card's "precision" (fp32 when absent) is left
as it is: it picks which graph a runtime loads.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # see train_wam.py

import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import quantize_monitor  # noqa: E402
import rpm_model  # noqa: E402
from rpm_model import INPUT_NAMES, OUTPUT_NAMES, RpmConfig, RpmStep  # noqa: E402
from wam_export import _atomic, monitor_torchscript, sha256_file, write_json_atomic  # noqa: E402

CARD_FORMAT = "tempowam-monitor-card/1"
OPSET = 17
PARITY_TOL = 1e-5
TORCHSCRIPT_FILE = "rpm_step.pt"
ONNX_FILE = "rpm_step.onnx"
DEFAULT_SAFETENSORS = "rpm.safetensors"
# The example slice length the graph is traced with: deliberately not one of the checked lengths.
TRACE_N_T = 2


class MonitorError(Exception):
    """A monitor folder that cannot be exported (bad card, weights that do not fit, parity)."""


def check_lengths(n_max: int) -> list[int]:
    """The slice lengths every export is checked at: 1, 3, 10 and n_max (those within 1..=n_max)."""
    return sorted({n for n in (1, 3, 10, n_max) if 1 <= n <= n_max})


def read_card(monitor_dir: Path) -> dict:
    path = monitor_dir / "monitor.json"
    if not path.is_file():
        raise MonitorError(f"{path}: not found (expected a monitor folder with monitor.json)")
    try:
        card = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise MonitorError(f"{path}: not valid JSON ({e})") from e
    if not isinstance(card, dict):
        raise MonitorError(f"{path}: the card must be a JSON object")
    if card.get("format") != CARD_FORMAT:
        raise MonitorError(f"{path}: format {card.get('format')!r}, expected {CARD_FORMAT!r}")
    if not isinstance(card.get("config"), dict):
        raise MonitorError(f"{path}: no \"config\" object")
    return card


def load_step(monitor_dir: Path, card: dict) -> RpmStep:
    """RpmStep built from the card's config with the folder's safetensors weights, loaded strictly."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    try:
        cfg = RpmConfig.from_dict(card["config"])
    except (TypeError, ValueError) as e:
        raise MonitorError(f"{monitor_dir / 'monitor.json'}: bad config: {e}") from e
    name = (card.get("files") or {}).get("safetensors", DEFAULT_SAFETENSORS)
    path = monitor_dir / name
    if not path.is_file():
        raise MonitorError(f"{path}: weights not found")
    want_sha = (card.get("sha256") or {}).get(name)
    if want_sha is not None and sha256_file(path) != want_sha:
        raise MonitorError(f"{path}: sha256 {sha256_file(path)} differs from the card's {want_sha}")
    try:
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as e:
        raise MonitorError(f"{path}: cannot read safetensors ({e})") from e

    step = RpmStep(cfg)
    expected = step.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    if missing or unexpected:
        raise MonitorError(f"{path}: keys do not match the {cfg.core} RPM of the card's config "
                           f"(docs/MONITOR.md): missing {missing}, unexpected {unexpected}")
    bad = [f"{k}: {list(tensors[k].shape)} (expected {list(v.shape)})"
           for k, v in expected.items() if tuple(tensors[k].shape) != tuple(v.shape)]
    if bad:
        raise MonitorError(f"{path}: shapes do not match the card's config {cfg.to_dict()}: " + "; ".join(bad))
    not_float = [f"{k}: {t.dtype}" for k, t in tensors.items() if not t.is_floating_point()]
    if not_float:
        raise MonitorError(f"{path}: non-float tensors: {not_float}")
    step.load_state_dict({k: t.to(torch.float32) for k, t in tensors.items()}, strict=True)
    step.eval().requires_grad_(False)

    n_params = sum(p.numel() for p in step.parameters())
    if isinstance(card.get("parameters"), int) and card["parameters"] != n_params:
        print(f"note: the card says {card['parameters']} parameters, the weights hold {n_params}", file=sys.stderr)
    return step


def check_inputs(cfg: RpmConfig, seed: int = 1234) -> list[tuple[torch.Tensor, ...]]:
    """Step inputs covering every checked n_t, first = 1 (zero state) and 0, t inside and past
    t_max - 1 (the clamp), and every task."""
    gen = torch.Generator().manual_seed(seed)
    ts = [0.0, 5.0, float(cfg.t_max - 1), float(cfg.t_max + 40)]
    out = []
    for i, n in enumerate(check_lengths(cfg.n_max)):
        out.append(rpm_model.step_inputs(cfg, n, gen, first=True, t=0.0, task=i))
        out.append(rpm_model.step_inputs(cfg, n, gen, first=False, t=ts[(i + 1) % len(ts)], task=i + 1))
        out.append(rpm_model.step_inputs(cfg, n, gen, first=False, t=ts[(i + 2) % len(ts)], task=i + 2))
    return out


def _diff(a, b) -> float:
    return max(float(np.abs(np.asarray(x, np.float32) - np.asarray(y, np.float32)).max()) for x, y in zip(a, b))


def _np(ts) -> list[np.ndarray]:
    return [t.detach().numpy() for t in ts]


def export_step(step: RpmStep, out_dir: Path) -> dict[str, float]:
    """Writes out_dir/rpm_step.pt and out_dir/rpm_step.onnx (each atomically) and checks them.
    Returns the max abs differences measured: {"reference", "torchscript", "onnx"}."""
    import onnx
    import onnxruntime as ort

    cfg = step.config
    step = step.eval()
    gen = torch.Generator().manual_seed(99)
    trace_inputs = rpm_model.step_inputs(cfg, min(TRACE_N_T, cfg.n_max), gen, first=False, t=1.0)
    checks = check_inputs(cfg)
    diffs = {"reference": 0.0, "torchscript": 0.0, "onnx": 0.0}

    with torch.no_grad():
        expected = [_np(step(*x)) for x in checks]
        # Eager step graph against the literal equations (Python ints, branches, index lookups).
        for x, (v, s) in zip(checks, expected):
            features, slice_, first, v_prev, t, task, state = x
            is_first = bool(first.item() == 1.0)
            ref_v, ref_s = step.decide(features[0], slice_[0], None if is_first else float(v_prev.item()),
                                       int(t.item()), int(task[0].argmax()), state[0])
            d = _diff([v.reshape(-1), s.reshape(-1)], [np.float32(ref_v).reshape(-1), ref_s.numpy()])
            diffs["reference"] = max(diffs["reference"], d)
            if d > PARITY_TOL:
                raise MonitorError(f"the step graph differs from the reference equations by {d:.3g} "
                                   f"(n_t {slice_.shape[1]}, t {t.item()}, first {is_first})")

        # TorchScript: trace (no Python branches remain; n_t is read from slice's shape inside
        # the graph, so the length stays dynamic). Saved through a buffer, as train_wam.py does.
        ts_bytes = monitor_torchscript(step, trace_inputs)
        ts_path = out_dir / TORCHSCRIPT_FILE
        _atomic(ts_path, lambda p: p.write_bytes(ts_bytes))
        loaded = torch.jit.load(str(ts_path))
        for x, exp in zip(checks, expected):
            d = _diff(exp, _np(loaded(*x)))
            diffs["torchscript"] = max(diffs["torchscript"], d)
            if d > PARITY_TOL:
                raise MonitorError(f"{ts_path}: differs from PyTorch by {d:.3g} at n_t {x[1].shape[1]}")

        # ONNX, opset 17, one file; the only dynamic axis is the slice length.
        onnx_path = out_dir / ONNX_FILE

        def onnx_write(p: Path) -> None:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message=".*legacy TorchScript-based ONNX export.*")
                # The act_gru's h0 is built inside the graph; the graph is batch 1 by contract.
                warnings.filterwarnings("ignore", message=".*batch_size other than 1.*GRU.*")
                warnings.filterwarnings("ignore", category=DeprecationWarning)
                warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
                torch.onnx.export(step, trace_inputs, str(p), dynamo=False, opset_version=OPSET,
                                  input_names=INPUT_NAMES, output_names=OUTPUT_NAMES,
                                  dynamic_axes={"slice": {1: "n_t"}}, do_constant_folding=True,
                                  export_params=True)
            onnx.checker.check_model(onnx.load(str(p)))

        _atomic(onnx_path, onnx_write)
        sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
        got_in = [i.name for i in sess.get_inputs()]
        got_out = [o.name for o in sess.get_outputs()]
        if got_in != INPUT_NAMES or got_out != OUTPUT_NAMES:
            raise MonitorError(f"{onnx_path}: graph inputs {got_in} / outputs {got_out}, "
                               f"expected {INPUT_NAMES} / {OUTPUT_NAMES}")
        for x, exp in zip(checks, expected):
            got = sess.run(OUTPUT_NAMES, {n: t.numpy() for n, t in zip(INPUT_NAMES, x)})
            d = _diff(exp, got)
            diffs["onnx"] = max(diffs["onnx"], d)
            if d > PARITY_TOL:
                raise MonitorError(f"{onnx_path}: differs from PyTorch by {d:.3g} at n_t {x[1].shape[1]}")
    return diffs


PRECISIONS = ("int8", "bf16")
# The card's "files" key and file name of each reduced precision.
VARIANTS = {"int8": ("onnx_int8", quantize_monitor.INT8_FILE),
            "bf16": ("torchscript_bf16", quantize_monitor.BF16_FILE)}


def export_variants(step: RpmStep, monitor_dir: Path, precisions) -> dict[str, float]:
    """Writes each reduced-precision step graph of `precisions` (each atomically) from the
    folder's fp32 ONNX graph / the weights, and checks it against fp32; returns {precision: max
    |v - v_fp32|}."""
    diffs = {}
    for precision in precisions:
        path = monitor_dir / VARIANTS[precision][1]
        if precision == "int8":
            _atomic(path, lambda p: quantize_monitor.write_int8(monitor_dir / ONNX_FILE, p))
        else:
            inputs = quantize_monitor.trace_inputs(step.config)
            _atomic(path, lambda p: quantize_monitor.write_bf16(step, inputs, p))
        try:
            diffs[precision] = quantize_monitor.check_variant(precision, path, step)
        except quantize_monitor.PrecisionError as e:
            path.unlink(missing_ok=True)
            raise MonitorError(str(e)) from None
    return diffs


def export_monitor(monitor_dir: str | Path, precisions=PRECISIONS,
                   variants_only: bool = False) -> tuple[dict, dict[str, float]]:
    """The whole export of one monitor folder; returns (the updated card, the measured diffs)."""
    monitor_dir = Path(monitor_dir)
    card = read_card(monitor_dir)
    step = load_step(monitor_dir, card)
    files = card.setdefault("files", {})
    sha = card.setdefault("sha256", {})
    if variants_only:
        onnx_path = monitor_dir / ONNX_FILE
        if files.get("onnx") != ONNX_FILE or not onnx_path.is_file() or sha.get(ONNX_FILE) != sha256_file(onnx_path):
            raise MonitorError(f"{onnx_path}: missing or not the card's (run without --variants-only first)")
        diffs = {}
    else:
        diffs = export_step(step, monitor_dir)
        # Only "files" and "sha256" gain entries; every other field (and key order) is kept.
        files["torchscript"] = TORCHSCRIPT_FILE
        files["onnx"] = ONNX_FILE
        sha[TORCHSCRIPT_FILE] = sha256_file(monitor_dir / TORCHSCRIPT_FILE)
        sha[ONNX_FILE] = sha256_file(monitor_dir / ONNX_FILE)
    diffs.update(export_variants(step, monitor_dir, precisions))
    for precision in precisions:
        key, name = VARIANTS[precision]
        files[key] = name
        sha[name] = sha256_file(monitor_dir / name)
    write_json_atomic(monitor_dir / "monitor.json", card)
    return card, diffs


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--monitor", required=True, help="monitor folder (monitor.json and rpm.safetensors)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--precisions", default=",".join(PRECISIONS),
                    help="reduced-precision step graphs to write, comma-separated: int8, bf16 (or none)")
    ap.add_argument("--variants-only", action="store_true",
                    help="write only the reduced-precision graphs, keeping the fp32 ones")
    args = ap.parse_args(argv)
    precisions = [p for p in args.precisions.split(",") if p and p != "none"]
    bad = [p for p in precisions if p not in PRECISIONS]
    if bad:
        raise SystemExit(f"export_monitor: --precisions {bad}: pick from {list(PRECISIONS)} (or none)")
    torch.set_num_threads(args.threads)
    try:
        card, diffs = export_monitor(args.monitor, precisions, args.variants_only)
    except MonitorError as e:
        raise SystemExit(f"export_monitor: {e}") from None
    cfg = card["config"]
    if not args.variants_only:
        print(f"{args.monitor}: wrote {TORCHSCRIPT_FILE} and {ONNX_FILE} ({cfg['core']}, d {cfg['d']}); "
              f"checked at n_t {check_lengths(cfg['n_max'])}: max abs diff vs eager PyTorch "
              f"torchscript {diffs['torchscript']:.2g}, onnx {diffs['onnx']:.2g} "
              f"(eager vs reference equations {diffs['reference']:.2g}); monitor.json updated")
    for p in precisions:
        name = VARIANTS[p][1]
        print(f"{args.monitor}: wrote {name} ({p}, {(Path(args.monitor) / name).stat().st_size / 1e6:.2f} MB); "
              f"max |v - v_fp32| over the check episodes {diffs[p]:.2g} "
              f"(tolerance {quantize_monitor.TOLERANCE[p]})")


if __name__ == "__main__":
    main()
