"""An evaluation sharded over Ray: every shard of `tempo eval --shard I/N` as a Ray task, then the
shards' folders merged into one run folder (`tempo report SHARDS... --merge OUT`) and reported.

    python -m tempowam.ray_eval --config configs/eval-full.toml --shards 4 --out runs/eval-full-ray
    python -m tempowam.ray_eval --config configs/eval-full.toml --shards 16 --out /shared/runs/full \\
        --address ray://head-node:10001 --tempo /opt/tempowam/bin/tempo

Each task runs the `tempo` binary (found with --tempo, $TEMPO_BIN, `tempo` on PATH, or this
checkout's newer target/release or target/debug build) into OUT/shard-I-of-N. A task that fails (a killed
worker, a lost node) is retried by Ray (--retries), and the retry resumes the shard's partial folder:
`tempo eval` appends only the episodes its results do not hold yet. On a multi-node cluster OUT must
be a folder every node sees (a shared file system), and the binary and the config must be at the
same paths on every node.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]


def find_tempo(explicit: str | None = None) -> str:
    """The `tempo` binary: `explicit`, $TEMPO_BIN, `tempo` on PATH, or this checkout's newest build."""
    for candidate in (explicit, os.environ.get("TEMPO_BIN"), shutil.which("tempo")):
        if candidate:
            return candidate
    built = [p for p in (ROOT / "target" / profile / "tempo" for profile in ("release", "debug")) if p.is_file()]
    if built:
        # The newest build: an old release binary may predate the flags this driver passes.
        return str(max(built, key=lambda p: p.stat().st_mtime))
    raise FileNotFoundError(
        "cannot find the tempo binary: build it (cargo build --release), put it on PATH, "
        "or name it with --tempo / $TEMPO_BIN")


def shard_dir(out: Path, index: int, count: int) -> Path:
    """Where shard `index` of `count` writes its run folder."""
    return out / f"shard-{index}-of-{count}"


def write_atomic(path: Path, text: str) -> None:
    """Writes `text` to `path` through a temp file and a rename, so a reader never sees half of it."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def without_timings(v):
    """A summary or episode (parsed JSON) without what differs between two runs of the same
    episodes: timings (`*_ms`, `*_seconds`, a chunk's `timing`) and the results lines' checksums. A
    merged sharded run and the single-process run agree on everything else."""
    if isinstance(v, dict):
        return {k: without_timings(x) for k, x in v.items()
                if not ("_ms" in k or k.endswith("_seconds") or k in ("check", "timing"))}
    if isinstance(v, list):
        return [without_timings(x) for x in v]
    return v


def run_shard(tempo: str, config: str, index: int, count: int, out: str, threads: int, extra: list[str],
              cwd: str, fail_once: str | None = None) -> dict:
    """Runs (or resumes) one shard with the binary; raises when it fails, so that Ray retries it.

    `fail_once` is a test hook: a marker file; when it does not exist yet, the shard's run is cut
    after it finished (half of its results lines are dropped, as a crash mid-run leaves them) and
    the task fails once."""
    folder = shard_dir(Path(out), index, count)
    cmd = [tempo, "eval", "--config", config, "--shard", f"{index}/{count}", "--out", str(folder),
           "--threads", str(threads), *extra]
    t0 = time.time()
    done = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"shard {index}/{count} failed ({' '.join(cmd)}):\n{done.stderr.strip()}")
    if fail_once is not None and not Path(fail_once).exists():
        results = folder / "results.jsonl"
        lines = results.read_text().splitlines(keepends=True)
        results.write_text("".join(lines[: len(lines) // 2]))
        Path(fail_once).write_text(f"shard {index}/{count} was cut once\n")
        raise RuntimeError(f"shard {index}/{count}: cut after {len(lines) // 2} of {len(lines)} episodes (test hook)")
    first = done.stdout.splitlines()[0] if done.stdout else ""
    return {"shard": f"{index}/{count}", "folder": str(folder), "seconds": time.time() - t0, "summary": first}


def evaluate(config: str, shards: int, out: str, *, tempo: str | None = None, address: str | None = None,
             num_cpus: int | None = None, threads: int = 1, retries: int = 2, extra: list[str] | None = None,
             cwd: str | None = None, fail_once: dict[int, str] | None = None) -> dict:
    """Runs every shard as a Ray task, merges the folders into OUT/merged and reports it.

    Returns what each shard's task returned, the merged folder and the wall time."""
    import ray

    if shards < 1:
        raise ValueError(f"--shards {shards}: must be at least 1")
    tempo = find_tempo(tempo)
    cwd = cwd or os.getcwd()
    out_path = Path(out).resolve()
    merged = out_path / "merged"
    if (merged / "results.jsonl").exists():
        raise FileExistsError(f"{merged} already holds a merged run: pick another --out, or delete it")
    out_path.mkdir(parents=True, exist_ok=True)
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(address=address, num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=threads, max_retries=retries, retry_exceptions=True)(run_shard)
        t0 = time.time()
        refs = [task.remote(tempo, config, i, shards, str(out_path), threads, extra or [], cwd,
                            (fail_once or {}).get(i)) for i in range(1, shards + 1)]
        done = ray.get(refs)
        wall = time.time() - t0
    finally:
        if started_here:
            ray.shutdown()
    folders = [shard_dir(out_path, i, shards) for i in range(1, shards + 1)]
    report = subprocess.run([tempo, "report", *map(str, folders), "--merge", str(merged)], cwd=cwd,
                            capture_output=True, text=True)
    if report.returncode != 0:
        raise RuntimeError(f"merging the shards failed:\n{report.stderr.strip()}")
    return {"shards": done, "merged": str(merged), "wall_seconds": wall, "report": report.stdout}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", required=True, help="the evaluation config (TOML)")
    ap.add_argument("--shards", type=int, required=True, help="how many shards (Ray tasks) to split the grid into")
    ap.add_argument("--out", required=True, help="folder of the shards' run folders and of merged/")
    ap.add_argument("--address", help="a running Ray cluster (ray://HOST:10001 or auto); default: a local one")
    ap.add_argument("--num-cpus", type=int, help="CPUs of the local cluster (default: all)")
    ap.add_argument("--threads", type=int, default=1, help="worker threads (and Ray CPUs) per shard")
    ap.add_argument("--retries", type=int, default=2, help="retries of a failed shard (each resumes its folder)")
    ap.add_argument("--tempo", help="the tempo binary (default: $TEMPO_BIN, PATH, or this checkout's build)")
    ap.add_argument("extra", nargs="*", help="more `tempo eval` flags, after --")
    args = ap.parse_args(argv)
    try:
        result = evaluate(args.config, args.shards, args.out, tempo=args.tempo, address=args.address,
                          num_cpus=args.num_cpus, threads=args.threads, retries=args.retries, extra=args.extra)
    except (FileNotFoundError, FileExistsError, ValueError, RuntimeError) as e:
        print(f"tempowam.ray_eval: {e}", file=sys.stderr)
        sys.exit(1)
    for s in result["shards"]:
        print(f"shard {s['shard']}: {s['seconds']:.1f} s: {s['summary']}")
    print(f"{len(result['shards'])} shards in {result['wall_seconds']:.1f} s")
    print(result["report"])
    summary = {k: v for k, v in result.items() if k != "report"}
    write_atomic(Path(result["merged"]) / "ray.json", json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
