#!/usr/bin/env python3
"""The routes toward the monitor decision's floor, measured side by side (docs/MONITOR.md, "Routes to
the floor"; issue 15 item 2).

    .venv/bin/python python/bench_monitor_routes.py --monitor monitors/rpm-fastwam-s2 --out docs/monitor/routes

Builds, from the monitor folder's fp32 ONNX step graph (`rpm_step.onnx`), every graph route and
times each, with the session options that ONNX Runtime offers, on one intra-op thread at batch 1
(the decision `tempo bench monitor` times: shared features, a slice of `n_t` actions):

* `fused`: the shipped fp32 graph, the action encoder as ONNX Runtime's fused `GRU` kernel;
* `loop`: every weight a MatMul, the input projections of all `n_t` actions as one MatMul and only
  the hidden-to-hidden product and the gates per action, in a `Loop` (what the int8 graph quantises);
* `unrolled`: the same with the recurrence written out for exactly `n_t` actions (no `Loop`);
* `int8 loop` (the shipped int8 graph) and `int8 unrolled`: both quantised as
  python/quantize_monitor.py quantises;
* the session options (graph optimisation basic / extended instead of all, memory pattern off, the
  CPU arena off) on the shipped fp32 and int8 graphs.

Before any timing each route is checked against the shipped fp32 graph on random decisions (fp32
routes within 1e-4 on v, int8 within quantize_monitor.TOLERANCE). The routes are then timed in
interleaved rounds (each round times a share of every route's decisions in turn, in an order that
rotates, with a pass of a buffer the size of the fp32 weights between them, numpy's `max` over it: a
floor measured the same way as `tempo bench monitor`'s, from Python); per route it reports p50 / p99
over every decision, the spread of the round medians, the ratio to the shipped fp32 graph (the
median of the per-round ratios) and to the floor, the nodes one decision executes, and, where the
graph takes any slice length, the same decision with a one-action slice. One profiled run per
graph (ONNX Runtime's own profiler) gives the share of a decision spent inside the kernels; the rest
is the session's dispatch between them. Last, the int8 graph's error on `v` over
quantize_monitor's check episodes, with every MatMul quantised and with each one in turn kept in
fp32 (where the error comes from). Writes OUT/routes.json (the command, the machine, every
figure) and OUT/routes.md, atomically.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # see train_wam.py

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import quantize_monitor  # noqa: E402
from rpm_model import INPUT_NAMES, OUTPUT_NAMES, RpmConfig  # noqa: E402
from wam_export import _atomic, write_json_atomic  # noqa: E402

FP32_TOL = 1e-4


class RouteError(Exception):
    """A monitor folder that cannot be measured, or a route that does not compute the decision."""


def machine() -> dict:
    """The CPU model, its caches, the instruction sets that matter here and the load."""
    model, flags = platform.processor() or "unknown", set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name":
                model = value.strip()
            elif key.strip() == "flags":
                flags = set(value.split())
    except OSError:
        pass
    caches = {}
    base = Path("/sys/devices/system/cpu/cpu0/cache")
    for index in sorted(base.glob("index*")) if base.exists() else []:
        try:
            level, kind = (index / "level").read_text().strip(), (index / "type").read_text().strip()
            caches[f"L{level}{'d' if kind == 'Data' else 'i' if kind == 'Instruction' else ''}"] = \
                (index / "size").read_text().strip()
        except OSError:
            continue
    wanted = ["avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "avx_vnni", "amx_int8"]
    return {"cpu": model, "cores": os.cpu_count(), "caches": caches,
            "instructions": [f for f in wanted if f in flags]}


def load_average() -> float | None:
    try:
        return float(Path("/proc/loadavg").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def session(path: Path, **options):
    """An ONNX Runtime CPU session on one intra-op thread with `options` set on its SessionOptions
    (`graph_optimization_level` by name: basic, extended, all)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    for key, value in options.items():
        if key == "graph_optimization_level":
            value = {"basic": ort.GraphOptimizationLevel.ORT_ENABLE_BASIC,
                     "extended": ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED,
                     "all": ort.GraphOptimizationLevel.ORT_ENABLE_ALL}[value]
        setattr(opts, key, value)
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    got_in, got_out = [i.name for i in sess.get_inputs()], [o.name for o in sess.get_outputs()]
    if got_in != INPUT_NAMES or got_out != OUTPUT_NAMES:
        raise RouteError(f"{path}: inputs {got_in} / outputs {got_out}, expected {INPUT_NAMES} / {OUTPUT_NAMES}")
    return sess


def executed_nodes(path: Path, n_t: int) -> int:
    """Nodes one decision executes before ONNX Runtime's fusions: the graph's, plus a `Loop` body's
    once per action."""
    import onnx

    total = 0
    for node in onnx.load(str(path)).graph.node:
        total += 1
        if node.op_type == "Loop":
            body = next(a.g for a in node.attribute if a.name == "body")
            total += n_t * len(body.node)
    return total


def decisions(cfg: RpmConfig, n_t: int, count: int, seed: int) -> list[dict]:
    """`count` random decisions: normal features and state, uniform[-1, 1] slice, a one-hot task."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        task = np.zeros((1, cfg.tasks), np.float32)
        task[0, i % cfg.tasks] = 1.0
        out.append({
            "features": rng.standard_normal((1, cfg.feature_dim), dtype=np.float32),
            "slice": rng.uniform(-1.0, 1.0, (1, n_t, cfg.action_dim)).astype(np.float32),
            "first": np.zeros((1, 1), np.float32),
            "v_prev": rng.uniform(0.0, 1.0, (1, 1)).astype(np.float32),
            "t": np.array([float(i % cfg.t_max)], np.float32),
            "task": task,
            "state": rng.standard_normal((1, cfg.state_dim), dtype=np.float32) * 0.1,
        })
    return out


def kernel_share(path: Path, options: dict, inputs: list[dict]) -> float:
    """Share of the decisions' time (ONNX Runtime's `model_run` events) spent inside the node
    kernels (its `kernel_time` events, a `Loop`'s body nodes counted, not the `Loop` itself), from
    one profiled run over `inputs` after a warm-up."""
    warm = 20
    with tempfile.TemporaryDirectory() as tmp:
        sess = session(path, enable_profiling=True, profile_file_prefix=str(Path(tmp) / "prof"), **options)
        for x in inputs[:warm] + inputs:
            sess.run(OUTPUT_NAMES, x)
        events = json.loads(Path(sess.end_profiling()).read_text())
    runs = sorted(e["ts"] for e in events if e.get("cat") == "Session" and e.get("name") == "model_run")
    start = runs[warm] if len(runs) > warm else 0   # the warm-up's decisions are left out
    events = [e for e in events if e.get("ts", 0) >= start]
    run = sum(e["dur"] for e in events if e.get("cat") == "Session" and e.get("name") == "model_run")
    # A Loop's own kernel time holds its body's nodes, which are profiled as well
    kernels = sum(e["dur"] for e in events if e.get("cat") == "Node" and e.get("name", "").endswith("_kernel_time")
                  and e.get("args", {}).get("op_name") != "Loop")
    return kernels / run if run > 0 else float("nan")


def int8_sensitivity(cfg: RpmConfig, fp32: Path, plain: Path, tmp: Path) -> list[dict]:
    """The int8 graph's error on `v` (mean and max |v - v_fp32| over quantize_monitor's check
    episodes) with every MatMul of `plain` (fp32's MatMul graph) quantised, and with each one in
    turn kept in fp32."""
    import onnx

    episodes = quantize_monitor.check_episodes(cfg)
    want = np.array(quantize_monitor.run_episodes(quantize_monitor.onnx_runner(fp32), cfg, episodes))
    model = onnx.load(str(plain))
    names = [n.name for n in model.graph.node if n.op_type == "MatMul"]
    names += [b.name for n in model.graph.node if n.op_type == "Loop"
              for b in next(a.g for a in n.attribute if a.name == "body").node if b.op_type == "MatMul"]
    rows = []
    out = tmp / "sensitivity.onnx"
    for kept in [None, *names]:
        quantize_monitor.quantise(plain, out, (kept,) if kept else ())
        got = np.array(quantize_monitor.run_episodes(quantize_monitor.onnx_runner(out), cfg, episodes))
        err = np.abs(got - want)
        rows.append({"kept_fp32": kept, "mean_abs_diff_v": float(err.mean()), "max_abs_diff_v": float(err.max())})
    return rows


def build_routes(monitor: Path, tmp: Path, n_t: int) -> list[dict]:
    """Every route: name, precision, graph path, session options, whether it takes any n_t."""
    import onnx

    fp32 = monitor / "rpm_step.onnx"
    if not fp32.is_file():
        raise RouteError(f"{fp32} is missing: export the monitor first "
                         f"(.venv/bin/python python/export_monitor.py --monitor {monitor})")
    loop, unrolled = tmp / "loop.onnx", tmp / "unrolled.onnx"
    onnx.save(quantize_monitor.matmul_graph(fp32), str(loop))
    onnx.save(quantize_monitor.matmul_graph(fp32, n_t), str(unrolled))
    int8_loop, int8_unrolled = tmp / "int8_loop.onnx", tmp / "int8_unrolled.onnx"
    quantize_monitor.write_int8(fp32, int8_loop)
    quantize_monitor.write_int8(fp32, int8_unrolled, n_t)
    routes = [
        {"route": "fused", "precision": "fp32", "graph": fp32, "options": {}, "any_n_t": True},
        {"route": "loop", "precision": "fp32", "graph": loop, "options": {}, "any_n_t": True},
        {"route": "unrolled", "precision": "fp32", "graph": unrolled, "options": {}, "any_n_t": False},
        {"route": "loop", "precision": "int8", "graph": int8_loop, "options": {}, "any_n_t": True},
        {"route": "unrolled", "precision": "int8", "graph": int8_unrolled, "options": {}, "any_n_t": False},
    ]
    variants = [("optimisation basic", {"graph_optimization_level": "basic"}),
                ("optimisation extended", {"graph_optimization_level": "extended"}),
                ("memory pattern off", {"enable_mem_pattern": False}),
                ("CPU arena off", {"enable_cpu_mem_arena": False})]
    for base in (routes[0], routes[3]):
        for label, options in variants:
            routes.append({**base, "route": f"{base['route']}, {label}", "options": options})
    return routes


def first_v(sess, inputs: list[dict]) -> list[float]:
    """`v` of each decision of `inputs` on `sess`."""
    return [float(sess.run(["v"], x)[0].reshape(-1)[0]) for x in inputs]


def check(route: dict, sess, want: list[float], inputs: list[dict]) -> float:
    """Max |v - v_fp32| of the route (its session `sess`) over `inputs`, whose fp32 `v` are `want`;
    RouteError beyond its tolerance."""
    diff = max(abs(a - b) for a, b in zip(first_v(sess, inputs), want))
    tol = FP32_TOL if route["precision"] == "fp32" else quantize_monitor.TOLERANCE[route["precision"]]
    if not diff <= tol:
        raise RouteError(f"route {route['precision']} {route['route']}: v differs from the shipped fp32 graph "
                         f"by {diff:.3g} (tolerance {tol})")
    return diff


def timed(sess, inputs: list[dict]) -> list[float]:
    out = []
    for x in inputs:
        t = time.perf_counter()
        sess.run(OUTPUT_NAMES, x)
        out.append((time.perf_counter() - t) * 1e3)
    return out


def floor_pass(buf: np.ndarray, passes: int) -> float:
    """Median of `passes` timed passes over `buf` after 5 that warm it up (ms): numpy's `max`, a
    vectorised reduction bound by the loads (its `sum` is not: pairwise, 3x slower here)."""
    times = []
    for i in range(passes + 5):
        t = time.perf_counter()
        buf.max()
        if i >= 5:
            times.append((time.perf_counter() - t) * 1e3)
    return float(np.median(times))


def quantile(xs: list[float], q: float) -> float:
    """Nearest rank, as tempo_core::quantile::nearest_rank."""
    s = sorted(xs)
    return s[max(0, min(len(s) - 1, int(np.ceil(q * len(s))) - 1))]


def measure(monitor: Path, count: int, rounds: int, seed: int, progress: bool = True) -> dict:
    card = json.loads((monitor / "monitor.json").read_text())
    cfg, n_t = RpmConfig.from_dict(card["config"]), card.get("n_p", 10)
    load_before = load_average()
    with tempfile.TemporaryDirectory() as tmp:
        routes = build_routes(monitor, Path(tmp), n_t)
        check_inputs = decisions(cfg, n_t, 32, seed + 1) + decisions(cfg, 1, 8, seed + 2)
        want = first_v(session(routes[0]["graph"]), check_inputs)
        for r in routes:
            sess = session(r["graph"], **r["options"])
            k = len(check_inputs) if r["any_n_t"] else 32   # a fixed-n_t graph takes n_t actions only
            r["max_abs_diff"] = check(r, sess, want[:k], check_inputs[:k])
            r["sessions"] = {n_t: sess}
            timed(sess, decisions(cfg, n_t, 20, seed + 3))   # warm-up
            if r["any_n_t"]:
                r["sessions"][1] = r["sessions"][n_t]
            r["nodes"] = executed_nodes(r["graph"], n_t)
        cells = [(i, n) for i, r in enumerate(routes) for n in sorted(r["sessions"], reverse=True)]
        inputs = {n: decisions(cfg, n, count, seed) for n in {n_t, 1}}
        buf = np.arange(card["parameters"], dtype=np.float32) % 1024
        per = max(1, count // rounds)
        times = {c: [] for c in cells}
        round_medians = {c: [] for c in cells}
        floors = []
        for k in range(rounds):
            for i, n in cells[k % len(cells):] + cells[: k % len(cells)]:
                t = timed(routes[i]["sessions"][n], inputs[n][k * per:(k + 1) * per])
                times[(i, n)].extend(t)
                round_medians[(i, n)].append(float(np.median(t)))
                floors.append(floor_pass(buf, 10))
            if progress:
                print(f"round {k + 1} / {rounds}", file=sys.stderr, flush=True)
        floor_ms = float(np.median(floors))
        rows = []
        for i, r in enumerate(routes):
            main_cell, n1 = (i, n_t), ((i, 1) if r["any_n_t"] else None)
            ratios = [a / b for a, b in zip(round_medians[main_cell], round_medians[(0, n_t)])]
            p50 = quantile(times[main_cell], 0.5)
            rows.append({
                "precision": r["precision"], "route": r["route"], "options": r["options"],
                "nodes_executed": r["nodes"], "max_abs_diff_v": r["max_abs_diff"],
                "p50_ms": p50, "p99_ms": quantile(times[main_cell], 0.99),
                "round_median_min_ms": min(round_medians[main_cell]),
                "round_median_max_ms": max(round_medians[main_cell]),
                "over_shipped_fp32": float(np.median(ratios)),
                "p50_over_floor": p50 / floor_ms,
                "p50_n1_ms": quantile(times[n1], 0.5) if n1 else None,
                "kernel_share": kernel_share(r["graph"], r["options"], inputs[n_t][:200]),
            })
        fp32_matmul = next(r["graph"] for r in routes if (r["precision"], r["route"]) == ("fp32", "loop"))
        sensitivity = int8_sensitivity(cfg, routes[0]["graph"], fp32_matmul, Path(tmp))
    import onnxruntime

    return {
        "command": " ".join(["python/bench_monitor_routes.py", *sys.argv[1:]]),
        "monitor": card["name"], "parameters": card["parameters"], "n_t": n_t,
        "decisions": per * rounds, "rounds": rounds, "seed": seed,
        "onnxruntime": onnxruntime.__version__, "machine": machine(),
        "load_before": load_before, "load_after": load_average(),
        "floor_ms": floor_ms, "floor_best_ms": float(min(floors)),
        "floor_bytes": int(buf.nbytes), "rows": rows, "int8_sensitivity": sensitivity,
    }


def markdown(res: dict) -> str:
    m = res["machine"]
    caches = ", ".join(f"{k} {v}" for k, v in m["caches"].items())
    lines = [
        f"`{res['command']}`", "",
        f"monitor {res['monitor']} ({res['parameters']} parameters), n_t = {res['n_t']}, {res['decisions']} decisions "
        f"per route over {res['rounds']} interleaved rounds, one thread, batch 1, onnxruntime {res['onnxruntime']} "
        f"(Python); {m['cpu']}, {m['cores']} cores, {caches}, {' '.join(m['instructions'])}; "
        f"load {res['load_before']} -> {res['load_after']}", "",
        f"floor: numpy's max over a buffer of the fp32 weights' size ({res['floor_bytes'] / 1e6:.1f} MB), "
        f"between the routes: {res['floor_ms']:.3f} ms (best {res['floor_best_ms']:.3f})", "",
        "x fused = median over rounds of the route's round median over the shipped fp32 graph's; kernels = share "
        "of a decision inside the node kernels (ONNX Runtime's profiler), the rest is dispatch between them; "
        "nodes = nodes one decision executes before ONNX Runtime's fusions.", "",
        "| precision | route | p50 (ms) | p99 (ms) | round medians (ms) | x fused | p50 / floor | p50 at n_t = 1 (ms) "
        "| kernels | nodes | max abs diff v |",
        "|---|---|---:|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in res["rows"]:
        n1 = f"{r['p50_n1_ms']:.3f}" if r["p50_n1_ms"] is not None else "-"
        lines.append(
            f"| {r['precision']} | {r['route']} | {r['p50_ms']:.3f} | {r['p99_ms']:.3f} | "
            f"{r['round_median_min_ms']:.3f}-{r['round_median_max_ms']:.3f} | {r['over_shipped_fp32']:.2f} | "
            f"{r['p50_over_floor']:.2f} | {n1} | {100 * r['kernel_share']:.0f}% | {r['nodes_executed']} | "
            f"{r['max_abs_diff_v']:.1e} |")
    lines += [
        "", "int8 error on v over quantize_monitor's check episodes (12 decisions per task), with every MatMul "
        "quantised and with one kept in fp32:", "",
        "| kept in fp32 | mean abs diff v | x all int8 | max abs diff v |", "|---|---:|---:|---:|",
    ]
    base = res["int8_sensitivity"][0]["mean_abs_diff_v"]
    for r in res["int8_sensitivity"]:
        lines.append(f"| {r['kept_fp32'] or '(none)'} | {r['mean_abs_diff_v']:.2e} | "
                     f"{r['mean_abs_diff_v'] / base:.2f} | {r['max_abs_diff_v']:.2e} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--monitor", type=Path, required=True, help="monitor folder with rpm_step.onnx")
    ap.add_argument("--out", type=Path, required=True, help="folder for routes.json and routes.md")
    ap.add_argument("--decisions", type=int, default=500, help="decisions per route and slice length")
    ap.add_argument("--rounds", type=int, default=10, help="interleaved rounds")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.decisions < args.rounds or args.rounds < 1:
        ap.error("--decisions must be at least --rounds, and --rounds at least 1")
    try:
        res = measure(args.monitor, args.decisions, args.rounds, args.seed)
    except (RouteError, OSError, KeyError, json.JSONDecodeError) as e:
        print(f"bench_monitor_routes: {e}", file=sys.stderr)
        return 1
    args.out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out / "routes.json", res)
    _atomic(args.out / "routes.md", lambda p: p.write_text(markdown(res)))
    print(markdown(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
