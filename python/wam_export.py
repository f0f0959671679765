"""Export of a trained WAM-zoo stand-in (python/train_wam.py) to the formats the Rust runtimes load:
TorchScript, ONNX (opset 17, single file) and safetensors, each checked against eager PyTorch, with
the model card (docs/ZOO.md is the contract). Files are written atomically (temp file + rename).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

import wam_models

CARD_FORMAT = "tempowam-model-card/1"
OPSET = 17
# TorchScript and ONNX against eager PyTorch, max abs difference: the bar of the Rust conformance
# test (tempo-backends/tests/conformance.rs). Five Euler steps accumulate float32 rounding: 1e-5
# is too tight for trained weights (1.3e-5 was seen on ONNX at batch 5).
PARITY_TOL = 1e-4



_UMASK = os.umask(0)
os.umask(_UMASK)



def monitor_torchscript(module: nn.Module, trace_inputs: tuple) -> bytes:
    """`module` (a monitor step graph) traced on `trace_inputs` as TorchScript, its bytes saved
    through a buffer (a zip archive saved to a path is named after the temporary file), with the
    tracer's and torch.jit's deprecation warnings silenced: the step has no Python branches left and
    reads n_t from the slice's shape, so the traced length stays dynamic."""
    with torch.no_grad(), warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        warnings.filterwarnings("ignore", message=".*torch.jit.*deprecated.*")
        traced = torch.jit.trace(module, trace_inputs, check_trace=False)
    buf = io.BytesIO()
    torch.jit.save(traced, buf)
    return buf.getvalue()

def _tmp(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def _atomic(path: Path, write) -> None:
    """write(tmp_path) then os.replace(tmp_path, path)."""
    tmp = _tmp(path)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_UMASK)  # some writers (safetensors) create 0600 files
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_json_atomic(path: Path, obj) -> None:
    def w(tmp: Path) -> None:
        with open(tmp, "w") as f:
            json.dump(obj, f, indent=2)
            f.write("\n")

    _atomic(path, w)


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 16), b""):
            h.update(chunk)
    return h.hexdigest()


def image_side(model: nn.Module) -> int:
    """The side of the image a model reads (0: none)."""
    return getattr(model.arch, "image", 0) if model.family == "fastwam" else 0


def input_names(model: nn.Module, part: str = "model") -> list[str]:
    """The graph inputs of `part` ("model" or "encoder"), in order (docs/ZOO.md)."""
    names = ["state", "task"] + (["image"] if image_side(model) else [])
    return names + (["noise"] if part == "model" and model.family == "fastwam" else [])


def example_inputs(model: nn.Module, batch: int, gen: torch.Generator, part: str = "model") -> tuple[torch.Tensor, ...]:
    """Random graph inputs: normal states, one-hot tasks (cycling), uniform [0, 1] images, normal
    noise (fastwam model)."""
    state = torch.randn(batch, model.state_dim, generator=gen)
    task = torch.zeros(batch, model.num_tasks)
    task[torch.arange(batch), torch.arange(batch) % model.num_tasks] = 1.0
    out = [state, task]
    side = image_side(model)
    if side:
        out.append(torch.rand(batch, 3, side, side, generator=gen))
    if part == "model" and model.family == "fastwam":
        out.append(torch.randn(batch, model.horizon, model.action_dim, generator=gen))
    return tuple(out)


def _as_tuple(out) -> tuple[torch.Tensor, ...]:
    return tuple(out) if isinstance(out, (tuple, list)) else (out,)


def _max_diff(a: tuple[torch.Tensor, ...], b) -> float:
    return max(float((x - torch.as_tensor(np.asarray(y))).abs().max()) for x, y in zip(a, b))


def _export_part(module: nn.Module, ref_model: nn.Module, part: str, out_dir: Path, stem: str,
                 input_names: list[str], output_names: list[str]) -> dict[str, str]:
    """TorchScript + ONNX + safetensors of one module, each checked at batch 1 and 5."""
    import onnx
    import onnxruntime as ort
    from safetensors.torch import save_file

    module.eval()
    gen = torch.Generator().manual_seed(1234)
    trace_inputs = example_inputs(ref_model, 2, gen, part)
    checks = [example_inputs(ref_model, b, gen, part) for b in (1, 5)]
    files = {"torchscript": f"{stem}.pt", "onnx": f"{stem}.onnx", "safetensors": f"{stem}.safetensors"}

    with torch.no_grad():
        expected = [_as_tuple(module(*x)) for x in checks]
        for exp in expected:
            if len(exp) != len(output_names):
                raise RuntimeError(f"{stem}: forward returned {len(exp)} outputs, the card lists {output_names}")

        # TorchScript (trace; every reshape in wam_models is batch-generic).
        traced = torch.jit.trace(module, trace_inputs, check_trace=False)
        # Through a buffer: a zip archive saved to a path is named after the (temporary) file.
        buf = io.BytesIO()
        torch.jit.save(traced, buf)
        _atomic(out_dir / files["torchscript"], lambda p: p.write_bytes(buf.getvalue()))
        loaded = torch.jit.load(str(out_dir / files["torchscript"]))
        for x, exp in zip(checks, expected):
            got = _as_tuple(loaded(*x))
            diff = _max_diff(exp, got)
            if diff > PARITY_TOL:
                raise RuntimeError(f"{files['torchscript']}: differs from PyTorch by {diff:.3g} at batch {x[0].shape[0]}")

        # ONNX, opset 17, one file, dynamic batch on every input and output.
        dyn = {n: {0: "batch"} for n in input_names + output_names}

        def onnx_write(p: Path) -> None:
            with warnings.catch_warnings():
                # The GRU's initial state is computed inside the graph (not a graph input), and
                # no sequence lengths are passed: the graph is batch-generic, checked below.
                warnings.filterwarnings("ignore", message=".*batch_size other than 1.*GRU.*")
                # dynamo=False (the TorchScript-based exporter) is the documented choice here.
                warnings.filterwarnings("ignore", message=".*legacy TorchScript-based ONNX export.*")
                _onnx_export(p)
            m = onnx.load(str(p))
            onnx.checker.check_model(m)

        def _onnx_export(p: Path) -> None:
            torch.onnx.export(module, trace_inputs, str(p), dynamo=False, opset_version=OPSET,
                              input_names=input_names, output_names=output_names, dynamic_axes=dyn,
                              do_constant_folding=True, export_params=True)

        _atomic(out_dir / files["onnx"], onnx_write)
        sess = ort.InferenceSession(str(out_dir / files["onnx"]), providers=["CPUExecutionProvider"])
        got_names = [o.name for o in sess.get_outputs()]
        if got_names != output_names or [i.name for i in sess.get_inputs()] != input_names:
            raise RuntimeError(f"{files['onnx']}: graph I/O names differ from the card")
        for x, exp in zip(checks, expected):
            got = sess.run(output_names, {n: t.numpy() for n, t in zip(input_names, x)})
            diff = _max_diff(exp, got)
            if diff > PARITY_TOL:
                raise RuntimeError(f"{files['onnx']}: differs from PyTorch by {diff:.3g} at batch {x[0].shape[0]}")

    # safetensors: the state_dict, float32, contiguous.
    tensors = {k: v.detach().to(torch.float32).contiguous().clone() for k, v in module.state_dict().items()}
    _atomic(out_dir / files["safetensors"], lambda p: save_file(tensors, str(p), metadata={"format": "pt"}))
    return files


def export_model(model: nn.Module, out_dir: str | Path, *, name: str, instructions: list[str],
                 normalization: dict, training: dict, default_execution: int | None = None) -> dict:
    """Writes every weight file and card.json (last) into out_dir; returns the card."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    model = model.eval()
    family = model.family
    if len(instructions) != model.num_tasks:
        raise ValueError(f"{len(instructions)} instructions for a model with {model.num_tasks} tasks")
    inputs = input_names(model)
    outputs = (["actions", "features", "attention", "future_states"] if family == "fastwam"
               else ["actions", "features", "latent"])
    if default_execution is None:
        default_execution = wam_models.FASTWAM_EXECUTION if family == "fastwam" else wam_models.MOTUS_EXECUTION
    default_execution = min(default_execution, model.horizon)

    files = _export_part(model, model, "model", out_dir, "model", inputs, outputs)
    card = {
        "format": CARD_FORMAT,
        "name": name,
        "family": family,
        "horizon": model.horizon,
        "default_execution": default_execution,
        "state_dim": model.state_dim,
        "action_dim": model.action_dim,
        "feature_dim": model.feature_dim,
        "instructions": list(instructions),
        "arch": model.arch.to_dict(),
        "normalization": normalization,
        "inputs": inputs,
        "outputs": outputs,
        "files": files,
    }
    weight_files = list(files.values())
    if family == "fastwam":
        enc_inputs = input_names(model, "encoder")
        enc_files = _export_part(model.encoder(), model, "encoder", out_dir, "encoder", enc_inputs, ["features"])
        card["encoder"] = {"inputs": enc_inputs, "outputs": ["features"], "files": enc_files}
        weight_files += list(enc_files.values())
    card["sha256"] = {f: sha256_file(out_dir / f) for f in weight_files}
    card["training"] = training
    write_json_atomic(out_dir / "card.json", card)
    return card
