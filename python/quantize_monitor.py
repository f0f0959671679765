"""Reduced-precision step graphs of the RPM monitor (docs/MONITOR.md, "Precision").

python/export_monitor.py calls this after it has written the fp32 step graphs:

* `int8` (ONNX Runtime): the fp32 ONNX graph rewritten so that every weight matrix is a MatMul
  (`Gemm` -> `MatMul` + `Add`; the action encoder's `GRU` node -> one MatMul of the input
  projections of all n_t actions and a `Loop` whose body holds the hidden-to-hidden MatMul and the
  gates), then quantised by ONNX Runtime's dynamic quantisation (`onnxruntime.quantization.
  quantize_dynamic`: int8 weights per output channel, activations quantised per call, the Loop's
  body included). Embeddings and biases stay fp32.
* `bf16` (libtorch): the TorchScript step with bfloat16 weights and arithmetic, fp32 in and out.

Each variant is checked against the fp32 graph over autoregressive episodes (its own state and
v_prev carried, as a deployment does) within a tolerance per precision on v: TOLERANCE.
"""

from __future__ import annotations

import logging
import tempfile
from pathlib import Path

import numpy as np
import torch

import rpm_model
from rpm_model import INPUT_NAMES, OUTPUT_NAMES, RpmConfig, RpmStep
from wam_export import monitor_torchscript

INT8_FILE = "rpm_step_int8.onnx"
BF16_FILE = "rpm_step_bf16.pt"
# Max |v - v_fp32| per decision over the check episodes (v in [0, 1]); the same bounds are the
# Rust conformance tests' (tempo-backends/tests/monitor_precision.rs).
TOLERANCE = {"int8": 2e-2, "bf16": 2e-2}


class PrecisionError(Exception):
    """A variant that cannot be written or does not match fp32 within its tolerance."""


def gemm_to_matmul(model) -> int:
    """Rewrites every Gemm of `model` whose B is an initializer (alpha = beta = 1, no transA) into
    MatMul(A, B as [in, out]) + Add(C): dynamic quantisation quantises MatMul, not Gemm. Returns
    how many were rewritten."""
    from onnx import helper, numpy_helper

    inits = {i.name: i for i in model.graph.initializer}
    nodes, n = [], 0
    for node in model.graph.node:
        attrs = {a.name: helper.get_attribute_value(a) for a in node.attribute}
        plain = attrs.get("alpha", 1.0) == 1.0 and attrs.get("beta", 1.0) == 1.0 and not attrs.get("transA", 0)
        if node.op_type != "Gemm" or node.input[1] not in inits or not plain:
            nodes.append(node)
            continue
        w = numpy_helper.to_array(inits[node.input[1]])
        w = w.T if attrs.get("transB", 0) else w
        w_name = f"{node.input[1]}_in_out"
        model.graph.initializer.append(numpy_helper.from_array(np.ascontiguousarray(w), w_name))
        has_bias = len(node.input) > 2 and node.input[2] != ""
        product = f"{node.output[0]}_product" if has_bias else node.output[0]
        nodes.append(helper.make_node("MatMul", [node.input[0], w_name], [product], name=f"{node.name}_matmul"))
        if has_bias:
            nodes.append(helper.make_node("Add", [product, node.input[2]], [node.output[0]], name=f"{node.name}_bias"))
        n += 1
    del model.graph.node[:]
    model.graph.node.extend(nodes)
    return n


def gru_gates(mk, xt: str, h_in: str, h_out: str, r_t: str, r_b: str, split: str, p: str = "") -> list:
    """The nodes of one GRU step (ONNX gate order z, r, h; linear_before_reset = 1): `h_out` from
    the input projection `xt` [1, 3d] (bias included) and `h_in` [1, d], with the hidden-to-hidden
    matrix `r_t` [d, 3d] and its bias `r_b`. Every name but the inputs and `h_out` is prefixed `p`."""
    return [
        mk("MatMul", [h_in, r_t], [f"{p}hr0"], name=f"{p}hidden"),
        mk("Add", [f"{p}hr0", r_b], [f"{p}hr"], name=f"{p}hidden_bias"),
        mk("Split", [xt, split], [f"{p}xz", f"{p}xr", f"{p}xh"], axis=-1, name=f"{p}split_x"),
        mk("Split", [f"{p}hr", split], [f"{p}hz", f"{p}hrr", f"{p}hh"], axis=-1, name=f"{p}split_h"),
        mk("Add", [f"{p}xz", f"{p}hz"], [f"{p}az"], name=f"{p}az"), mk("Sigmoid", [f"{p}az"], [f"{p}z"], name=f"{p}z"),
        mk("Add", [f"{p}xr", f"{p}hrr"], [f"{p}ar"], name=f"{p}ar"), mk("Sigmoid", [f"{p}ar"], [f"{p}r"], name=f"{p}r"),
        mk("Mul", [f"{p}r", f"{p}hh"], [f"{p}rh"], name=f"{p}rh"),
        mk("Add", [f"{p}xh", f"{p}rh"], [f"{p}an"], name=f"{p}an"),
        mk("Tanh", [f"{p}an"], [f"{p}n"], name=f"{p}n"),
        # h = (1 - z) * n + z * h_in = n + z * (h_in - n)
        mk("Sub", [h_in, f"{p}n"], [f"{p}hmn"], name=f"{p}hmn"), mk("Mul", [f"{p}z", f"{p}hmn"], [f"{p}zh"], name=f"{p}zh"),
        mk("Add", [f"{p}n", f"{p}zh"], [h_out], name=f"{p}h_out"),
    ]


def unroll_act_gru(model, fixed_n_t: int | None = None) -> None:
    """Replaces the action encoder's GRU node (batch 1, h0 = 0, linear_before_reset = 1, the
    slice transposed to [n_t, 1, A] before it) by the input projections of all n_t actions as one
    MatMul and the hidden-to-hidden MatMul and the gates per action, leaving Y_h as the GRU gave
    it: in a `Loop` over the actions, or, with `fixed_n_t`, written out `fixed_n_t` times (a graph
    that then takes slices of exactly that length; the route measurement of
    python/bench_monitor_routes.py)."""
    from onnx import TensorProto, helper, numpy_helper

    grus = [n for n in model.graph.node if n.op_type == "GRU"]
    if len(grus) != 1:
        raise PrecisionError(f"expected one GRU node (act_gru), found {len(grus)}")
    gru = grus[0]
    attrs = {a.name: helper.get_attribute_value(a) for a in gru.attribute}
    if attrs.get("linear_before_reset") != 1 or attrs.get("direction", b"forward") != b"forward":
        raise PrecisionError(f"act_gru's GRU node has attributes {attrs}: not PyTorch's single forward GRU")
    inits = {i.name: i for i in model.graph.initializer}
    producer = {o: n for n in model.graph.node for o in n.output}
    transpose = producer.get(gru.input[0])
    if transpose is None or transpose.op_type != "Transpose" or transpose.input[0] != "slice":
        raise PrecisionError("act_gru's input is not the transposed `slice` input")
    w = numpy_helper.to_array(inits[gru.input[1]])[0]    # [3d, A], gates z, r, h
    r = numpy_helper.to_array(inits[gru.input[2]])[0]    # [3d, d]
    b = numpy_helper.to_array(inits[gru.input[3]])[0]    # [6d]: Wb then Rb
    d = r.shape[1]

    def const(name: str, arr: np.ndarray) -> str:
        model.graph.initializer.append(numpy_helper.from_array(np.ascontiguousarray(arr), name))
        return name

    p = "act_gru_unrolled"
    w_t, w_b = const(f"{p}/w_in_out", w.T.astype(np.float32)), const(f"{p}/w_bias", b[: 3 * d])
    r_t, r_b = const(f"{p}/r_in_out", r.T.astype(np.float32)), const(f"{p}/r_bias", b[3 * d:])
    axis0, one = const(f"{p}/axis0", np.array([0], np.int64)), const(f"{p}/one", np.array(1, np.int64))
    h0 = const(f"{p}/h0", np.zeros((1, d), np.float32))
    split = const(f"{p}/split", np.array([d, d, d], np.int64))
    x, xw = f"{p}/x", f"{p}/xw"
    mk = helper.make_node
    outer = [
        mk("Squeeze", ["slice", axis0], [x], name=f"{p}/squeeze"),          # [n_t, A]
        mk("MatMul", [x, w_t], [f"{p}/xw0"], name=f"{p}/projections"),     # [n_t, 3d]
        mk("Add", [f"{p}/xw0", w_b], [xw], name=f"{p}/projections_bias"),
    ]
    if fixed_n_t is None:
        body = helper.make_graph(
            [mk("Gather", [xw, "i"], ["xt"], axis=0, name="xt"),
             *gru_gates(mk, "xt", "h_in", "h_out", r_t, r_b, split),
             mk("Identity", ["cond_in"], ["cond_out"], name="cond")],
            "act_gru_step",
            [helper.make_tensor_value_info("i", TensorProto.INT64, []),
             helper.make_tensor_value_info("cond_in", TensorProto.BOOL, []),
             helper.make_tensor_value_info("h_in", TensorProto.FLOAT, [1, d])],
            [helper.make_tensor_value_info("cond_out", TensorProto.BOOL, []),
             helper.make_tensor_value_info("h_out", TensorProto.FLOAT, [1, d])],
        )
        recurrence = [
            mk("Shape", ["slice"], [f"{p}/shape"], name=f"{p}/shape"),
            mk("Gather", [f"{p}/shape", one], [f"{p}/n_t"], axis=0, name=f"{p}/n_t"),
            mk("Loop", [f"{p}/n_t", "", h0], [f"{p}/h_n"], body=body, name=f"{p}/loop"),
        ]
    else:
        if fixed_n_t < 1:
            raise PrecisionError(f"fixed_n_t must be at least 1, got {fixed_n_t}")
        if fixed_n_t == 1:
            rows = [mk("Identity", [xw], [f"{p}/x0"], name=f"{p}/rows")]
        else:   # opset 17's Split takes the sizes as an input
            rows = [mk("Split", [xw, const(f"{p}/ones", np.ones(fixed_n_t, np.int64))],
                       [f"{p}/x{i}" for i in range(fixed_n_t)], axis=0, name=f"{p}/rows")]
        h = h0
        recurrence = rows
        for i in range(fixed_n_t):
            h_next = f"{p}/h_n" if i == fixed_n_t - 1 else f"{p}/h{i + 1}"
            recurrence += gru_gates(mk, f"{p}/x{i}", h, h_next, r_t, r_b, split, p=f"{p}/step{i}/")
            h = h_next
    tail = [mk("Unsqueeze", [f"{p}/h_n", axis0], [gru.output[1]], name=f"{p}/y_h")]   # [1, 1, d]
    if any(gru.output[0] in n.input for n in model.graph.node):
        raise PrecisionError("the step graph reads act_gru's full output sequence Y; only Y_h is rebuilt")
    nodes = []
    for n in model.graph.node:
        if n is transpose:
            continue
        nodes.extend(outer + recurrence + tail if n is gru else [n])
    del model.graph.node[:]
    model.graph.node.extend(nodes)


def _reads(node) -> set[str]:
    """What `node` reads: its inputs and the outer-scope names its subgraphs read."""
    names = {i for i in node.input if i}
    for a in node.attribute:
        if a.g is not None and len(a.g.node):
            inner = {o for n in a.g.node for o in n.output} | {i.name for i in a.g.input}
            inner |= {i.name for i in a.g.initializer}
            names |= {i for n in a.g.node for i in _reads(n)} - inner
    return names


def drop_dead_nodes(model) -> None:
    """Nodes whose outputs nothing reads (no node, no graph output) are removed, repeatedly."""
    while True:
        read = {o.name for o in model.graph.output} | {i for n in model.graph.node for i in _reads(n)}
        keep = [n for n in model.graph.node if any(o in read for o in n.output)]
        if len(keep) == len(model.graph.node):
            return
        del model.graph.node[:]
        model.graph.node.extend(keep)


def toposort(model) -> None:
    """Orders the graph's nodes so that each comes after what it reads, subgraphs' outer-scope
    reads included (the quantiser appends its nodes at the end; ONNX's checker wants the order)."""
    nodes = list(model.graph.node)
    producer = {o: i for i, n in enumerate(nodes) for o in n.output}
    deps = [{producer[r] for r in _reads(n) if r in producer} for n in nodes]
    done, order = set(), []
    while len(order) < len(nodes):
        ready = [i for i in range(len(nodes)) if i not in done and deps[i] <= done]
        if not ready:
            raise PrecisionError("the int8 graph has a cycle")
        for i in ready:
            done.add(i)
            order.append(nodes[i])
    del model.graph.node[:]
    model.graph.node.extend(order)


def drop_unused_initializers(model) -> None:
    """Initializers no node reads, in the graph or its subgraphs, are removed."""
    used: set[str] = set()

    def collect(graph) -> None:
        for n in graph.node:
            used.update(n.input)
            for a in n.attribute:
                if a.g is not None and len(a.g.node):
                    collect(a.g)

    collect(model.graph)
    keep = [i for i in model.graph.initializer if i.name in used]
    del model.graph.initializer[:]
    model.graph.initializer.extend(keep)


def matmul_graph(fp32_onnx: Path, fixed_n_t: int | None = None):
    """The fp32 ONNX step graph with every weight matrix a MatMul and the action encoder's GRU
    written out (`unroll_act_gru`): what the int8 graph quantises, and an fp32 route of its own."""
    import onnx

    model = onnx.load(str(fp32_onnx))
    gemm_to_matmul(model)
    unroll_act_gru(model, fixed_n_t)
    drop_dead_nodes(model)
    drop_unused_initializers(model)
    onnx.checker.check_model(model)
    return model


def quantise(plain: Path, out: Path, keep_fp32: tuple[str, ...] = ()) -> None:
    """Writes at `out` the MatMul graph at `plain` (`matmul_graph`) quantised by ONNX Runtime's
    dynamic quantisation, every MatMul but those named in `keep_fp32` (not atomic)."""
    import onnx
    from onnxruntime.quantization import QuantType, quantize_dynamic

    with tempfile.TemporaryDirectory() as tmp:
        quantised = Path(tmp) / "int8.onnx"
        logging.getLogger().setLevel(logging.ERROR)  # its advice to pre-process: a fixed graph here
        quantize_dynamic(str(plain), str(quantised), weight_type=QuantType.QInt8, per_channel=True,
                         op_types_to_quantize=["MatMul"], nodes_to_exclude=list(keep_fp32),
                         extra_options={"EnableSubgraph": True})
        model = onnx.load(str(quantised))
    toposort(model)
    onnx.checker.check_model(model)
    onnx.save(model, str(out))


def write_int8(fp32_onnx: Path, out: Path, fixed_n_t: int | None = None) -> None:
    """Writes the int8 step graph at `out` from the fp32 ONNX step graph (not atomic: the caller
    writes to a temporary path)."""
    import onnx

    with tempfile.TemporaryDirectory() as tmp:
        plain = Path(tmp) / "matmul.onnx"
        onnx.save(matmul_graph(fp32_onnx, fixed_n_t), str(plain))
        quantise(plain, out)


class Bf16Step(torch.nn.Module):
    """The step graph in bfloat16 between fp32 inputs and outputs (t stays fp32: an index)."""

    def __init__(self, step: RpmStep):
        super().__init__()
        self.step = step.to(torch.bfloat16)

    def forward(self, features, slice, first, v_prev, t, task, state):
        b = torch.bfloat16
        v, s = self.step(features.to(b), slice.to(b), first.to(b), v_prev.to(b), t, task.to(b), state.to(b))
        return v.float(), s.float()


def write_bf16(step: RpmStep, trace_inputs: tuple, out: Path) -> None:
    """Writes the bf16 TorchScript step graph of (a copy of) `step` at `out` (not atomic)."""
    import copy

    module = Bf16Step(copy.deepcopy(step)).eval()
    out.write_bytes(monitor_torchscript(module, trace_inputs))


def check_episodes(cfg: RpmConfig, seed: int = 7) -> list[tuple[int, list[tuple[torch.Tensor, torch.Tensor, int]]]]:
    """Check episodes: per task one episode of 12 decisions, features normal, slices of n_t in
    (10, 10, 3, 10, 1, ...) uniform in [-1, 1], t = decision index. Returns [(task, [(features,
    slice, t)])]."""
    gen = torch.Generator().manual_seed(seed)
    lengths = [n for n in (10, 10, 3, 10, 1, 10, 7, 10, 10, 2, 10, cfg.n_max) if n <= cfg.n_max]
    out = []
    for task in range(cfg.tasks):
        decisions = []
        for i, n in enumerate(lengths):
            features = torch.randn(1, cfg.feature_dim, generator=gen)
            slice_ = torch.rand(1, n, cfg.action_dim, generator=gen) * 2.0 - 1.0
            decisions.append((features, slice_, i))
        out.append((task, decisions))
    return out


def run_episodes(run, cfg: RpmConfig, episodes) -> list[float]:
    """v of every decision of `episodes`, each run autoregressively through `run(*inputs) ->
    (v, state_next)` (numpy or torch outputs) with its own carried state and v_prev."""
    vs = []
    for task, decisions in episodes:
        state = torch.zeros(1, cfg.state_dim)
        v_prev = 0.0
        one_hot = torch.zeros(1, cfg.tasks)
        one_hot[0, task] = 1.0
        for i, (features, slice_, t) in enumerate(decisions):
            first = torch.full((1, 1), 1.0 if i == 0 else 0.0)
            v, s = run(features, slice_, first, torch.full((1, 1), v_prev), torch.tensor([float(t)]), one_hot, state)
            v_prev = float(np.asarray(v).reshape(-1)[0])
            state = torch.as_tensor(np.asarray(s, dtype=np.float32)).reshape(1, cfg.state_dim)
            vs.append(v_prev)
    return vs


def onnx_runner(path: Path):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    got_in, got_out = [i.name for i in sess.get_inputs()], [o.name for o in sess.get_outputs()]
    if got_in != INPUT_NAMES or got_out != OUTPUT_NAMES:
        raise PrecisionError(f"{path}: inputs {got_in} / outputs {got_out}, expected {INPUT_NAMES} / {OUTPUT_NAMES}")
    return lambda *x: sess.run(OUTPUT_NAMES, {n: t.numpy() for n, t in zip(INPUT_NAMES, x)})


def torchscript_runner(path: Path):
    module = torch.jit.load(str(path))

    def run(*x):
        with torch.no_grad():
            return tuple(o.numpy() for o in module(*x))
    return run


def check_variant(precision: str, path: Path, step: RpmStep) -> float:
    """Max |v - v_fp32| of the variant at `path` over the check episodes; PrecisionError above
    TOLERANCE[precision]."""
    cfg = step.config
    episodes = check_episodes(cfg)
    with torch.no_grad():
        want = run_episodes(lambda *x: step(*x), cfg, episodes)
    run = onnx_runner(path) if precision == "int8" else torchscript_runner(path)
    got = run_episodes(run, cfg, episodes)
    diff = max(abs(a - b) for a, b in zip(want, got))
    if not diff <= TOLERANCE[precision]:
        raise PrecisionError(f"{path}: v differs from fp32 by {diff:.3g} over the check episodes "
                             f"(tolerance {TOLERANCE[precision]})")
    return diff


def trace_inputs(cfg: RpmConfig) -> tuple:
    return rpm_model.step_inputs(cfg, min(2, cfg.n_max), torch.Generator().manual_seed(99), first=False, t=1.0)
