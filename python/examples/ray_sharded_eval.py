"""An evaluation sharded over Ray, on a local cluster: the toy grid (backbone `mock`, three schemes,
two tasks, two settings) split into shards that run as Ray tasks, merged back into one run folder
and reported, beside the same grid run in one process.

Run from the repository root after ``./scripts/setup.sh`` and a build of the binary::

    .venv/bin/python python/examples/ray_sharded_eval.py [SHARDS] [TRIALS]

It prints each shard's line, the merged report's first rows, and whether the merged summary equals
the single-process one (it must; timings aside). The same driver on a real grid and cluster:
``python -m tempowam.ray_eval --config configs/eval-full.toml --shards 64 --out DIR --address ...``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

from tempowam import ray_eval


def main() -> None:
    shards = int(sys.argv[1]) if len(sys.argv) > 1 else 2
    trials = int(sys.argv[2]) if len(sys.argv) > 2 else 4
    tempo = ray_eval.find_tempo()
    with tempfile.TemporaryDirectory(prefix="tempo-ray-example-") as tmp:
        config = Path(tmp) / "toy.toml"
        config.write_text(f"trials = {trials}\n")
        single = Path(tmp) / "single"
        subprocess.run([tempo, "eval", "--config", str(config), "--out", str(single), "--threads", "1"],
                       check=True, capture_output=True)
        result = ray_eval.evaluate(str(config), shards, str(Path(tmp) / "ray"), tempo=tempo, num_cpus=2)
        for s in result["shards"]:
            print(f"shard {s['shard']}: {s['summary']}")
        print(result["report"].splitlines()[0])
        merged = json.loads((Path(result["merged"]) / "summary.json").read_text())
        alone = json.loads((single / "summary.json").read_text())
        same = ray_eval.without_timings(merged) == ray_eval.without_timings(alone)
        print(f"merged summary equals the single-process one: {same}")
        if not same:
            sys.exit(1)


if __name__ == "__main__":
    main()
