"""Throughput of an evaluation sharded over Ray against `tempo eval`'s own threads, on this machine.

    python -m tempowam.ray_scaling --config configs/eval-quick.toml --out docs/ray

Four ways to run the same grid, alternated over --rounds rounds so that drift of the machine's
speed touches them alike: `tempo eval --threads 1`, `--threads 2`, and the Ray driver with a local
cluster of 1 and of 2 CPUs (one single-threaded shard per CPU at a time, --shards-per-worker shards
per CPU in all: each shard is a process that loads its models and waits for a Ray worker, so a few
large shards amortise that, and many small ones pay it per shard; rerun with another
--shards-per-worker to see it).
Writes OUT/scaling.json (every round, the CPU, the commands), OUT/scaling.md (the table) and
OUT/scaling.svg (episodes per second, the median of the rounds, with each round's value marked).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

try:  # as a module of the package, or as a file
    from . import ray_eval
except ImportError:  # pragma: no cover
    import ray_eval  # type: ignore[no-redef]


def cpu_model() -> str:
    """The CPU, from /proc/cpuinfo where there is one."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def episodes_of(folder: Path) -> int:
    """Episodes in a run folder's results."""
    return sum(1 for _ in open(folder / "results.jsonl"))


def threaded(tempo: str, config: str, threads: int, scratch: Path, cwd: str) -> tuple[float, int]:
    out = scratch / f"threads-{threads}-{time.time_ns()}"
    t0 = time.time()
    subprocess.run([tempo, "eval", "--config", config, "--out", str(out), "--threads", str(threads)], cwd=cwd,
                   check=True, capture_output=True)
    wall = time.time() - t0
    n = episodes_of(out)
    shutil.rmtree(out)
    return wall, n


def sharded(tempo: str, config: str, cpus: int, shards: int, scratch: Path, cwd: str) -> tuple[float, int]:
    import ray

    out = scratch / f"ray-{cpus}-{time.time_ns()}"
    ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False)
    try:
        t0 = time.time()
        result = ray_eval.evaluate(config, shards, str(out), tempo=tempo, cwd=cwd)
        wall = time.time() - t0
    finally:
        ray.shutdown()
    n = episodes_of(Path(result["merged"]))
    shutil.rmtree(out)
    return wall, n


def svg(rows: list[dict]) -> str:
    """A bar chart of episodes per second (median), each round's value as a dot."""
    w, h, left, bottom, bar = 640, 320, 170, 40, 36
    top = max(max(r["per_round"]) for r in rows) * 1.15
    scale = (w - left - 30) / top
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="13">',
           f'<rect width="{w}" height="{h}" fill="white"/>',
           f'<text x="{w / 2}" y="22" text-anchor="middle" font-size="15">episodes per second ({rows[0]["config"]})</text>']
    for i, r in enumerate(rows):
        y = 40 + i * (bar + 22)
        out.append(f'<text x="{left - 8}" y="{y + bar / 2 + 4}" text-anchor="end">{r["way"]}</text>')
        out.append(f'<rect x="{left}" y="{y}" width="{r["median"] * scale:.1f}" height="{bar}" fill="#4878a8"/>')
        out.append(f'<text x="{left + r["median"] * scale + 6:.1f}" y="{y + bar / 2 + 4}">{r["median"]:.1f}</text>')
        for v in r["per_round"]:
            out.append(f'<circle cx="{left + v * scale:.1f}" cy="{y + bar / 2}" r="3" fill="black"/>')
    axis_y = h - bottom + 10
    out.append(f'<line x1="{left}" y1="{axis_y}" x2="{w - 30}" y2="{axis_y}" stroke="black"/>')
    out.append("</svg>")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", required=True, help="the evaluation config (TOML)")
    ap.add_argument("--out", required=True, help="folder for scaling.{json,md,svg}")
    ap.add_argument("--rounds", type=int, default=3, help="rounds of the four ways, alternated")
    ap.add_argument("--shards-per-worker", type=int, default=2, help="shards per Ray worker (CPU)")
    ap.add_argument("--tempo", help="the tempo binary (default: as tempowam.ray_eval finds it)")
    args = ap.parse_args(argv)
    tempo = ray_eval.find_tempo(args.tempo)
    cwd = os.getcwd()
    ways = {
        "tempo eval --threads 1": lambda s: threaded(tempo, args.config, 1, s, cwd),
        "Ray, 1 worker": lambda s: sharded(tempo, args.config, 1, args.shards_per_worker, s, cwd),
        "tempo eval --threads 2": lambda s: threaded(tempo, args.config, 2, s, cwd),
        "Ray, 2 workers": lambda s: sharded(tempo, args.config, 2, 2 * args.shards_per_worker, s, cwd),
    }
    per_round: dict[str, list[float]] = {k: [] for k in ways}
    episodes = 0
    with tempfile.TemporaryDirectory(prefix="tempo-ray-scaling-") as scratch:
        for r in range(args.rounds):
            for name, run in ways.items():
                wall, episodes = run(Path(scratch))
                per_round[name].append(episodes / wall)
                print(f"round {r + 1}: {name}: {episodes} episodes in {wall:.1f} s ({episodes / wall:.1f}/s)", flush=True)
    rows = [{"way": k, "config": args.config, "median": statistics.median(v), "per_round": v} for k, v in per_round.items()]
    med = {r["way"]: r["median"] for r in rows}
    ratio = med["Ray, 2 workers"] / med["tempo eval --threads 2"]
    result = {"config": args.config, "episodes": episodes, "rounds": args.rounds,
              "shards_per_worker": args.shards_per_worker,
              "cpu": cpu_model(), "cores": os.cpu_count(), "tempo": tempo, "rows": rows,
              "ray2_over_threads2": ratio, "target": ">= 0.90"}
    md = ["| way | episodes / s (median) | per round |", "|---|---:|---|"]
    md += [f"| {r['way']} | {r['median']:.1f} | {', '.join(f'{v:.1f}' for v in r['per_round'])} |" for r in rows]
    md.append("")
    md.append(f"Ray at 2 workers / `tempo eval --threads 2`: {ratio:.3f} (target >= 0.90). {episodes} episodes of "
              f"`{args.config}` per run, {args.rounds} rounds, {args.shards_per_worker} shards per Ray worker; "
              f"CPU: {result['cpu']}.")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ray_eval.write_atomic(out / "scaling.json", json.dumps(result, indent=2) + "\n")
    ray_eval.write_atomic(out / "scaling.md", "\n".join(md) + "\n")
    ray_eval.write_atomic(out / "scaling.svg", svg(rows))
    print("\n".join(md))


if __name__ == "__main__":
    main()
