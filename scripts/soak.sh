#!/usr/bin/env bash
# Soak check of crash safety: runs an evaluation config once without a break, then again into a
# second folder while killing it (SIGKILL) at random moments, resuming after every kill, and checks
# that both folders end with the same results. Writes the verdict to docs/reliability/soak.json.
#   ./scripts/soak.sh [CONFIG]        (default configs/eval-full.toml; about 2x its run time)
# KILLS (default 8) bounds the kills, SEED (default 1) fixes their moments, THREADS (default: all
# cores) is passed to tempo eval; TEMPO names an already built binary; SOAK_OUT another verdict file.
set -euo pipefail
cd "$(dirname "$0")/.."
config=${1:-configs/eval-full.toml}
kills=${KILLS:-8}
RANDOM=${SEED:-1}
threads=${THREADS:-$(nproc)}
if [ -z "${TEMPO:-}" ]; then
    ./scripts/setup.sh
    cargo build --release --locked
    TEMPO=./target/release/tempo
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
start=$(date +%s)
"$TEMPO" eval --config "$config" --out "$work/straight" --threads "$threads" > "$work/straight.log" 2>&1
straight_s=$(( $(date +%s) - start ))
done_kills=0
delays=()
while :; do
    "$TEMPO" eval --config "$config" --out "$work/killed" --threads "$threads" > "$work/killed.log" 2>&1 &
    pid=$!
    if [ "$done_kills" -lt "$kills" ]; then
        delay=$(( RANDOM % 25 + 5 ))
        sleep "$delay"
        if kill -0 "$pid" 2>/dev/null; then
            kill -9 "$pid"
            wait "$pid" 2>/dev/null || true
            done_kills=$(( done_kills + 1 ))
            delays+=("$delay")
            echo "soak: killed after ${delay} s ($done_kills of $kills)"
            continue
        fi
    fi
    wait "$pid"
    break
done
verdict=${SOAK_OUT:-docs/reliability/soak.json}
mkdir -p "$(dirname "$verdict")"
python3 - "$work" "$config" "$straight_s" "$done_kills" "${delays[*]:-}" "$verdict" <<'PY'
import json, os, sys
work, config, straight_s, kills, delays, out = sys.argv[1:7]
def timing(k):
    # A results line's check is a hash over the whole line, timing included.
    return k.endswith("_ms") or k.endswith("_ms_success") or "seconds" in k or k == "check"
def strip(o):
    if isinstance(o, dict):
        return {k: strip(v) for k, v in o.items() if not timing(k)}
    if isinstance(o, list):
        return [strip(v) for v in o]
    return o
def results(d):
    keep = lambda l: {k: v for k, v in l.items() if not timing(k)}
    lines = [keep(json.loads(l)) for l in open(os.path.join(work, d, "results.jsonl"))]
    return sorted(lines, key=lambda l: json.dumps(l, sort_keys=True))
a = json.load(open(os.path.join(work, "straight", "summary.json")))
b = json.load(open(os.path.join(work, "killed", "summary.json")))
ra, rb = results("straight"), results("killed")
deltas = sorted(os.listdir(os.path.join(work, "straight", "delta")))
same_delta = all(open(os.path.join(work, x, "delta", f)).read() == open(os.path.join(work, "straight", "delta", f)).read()
                 for f in deltas for x in ["killed"])
verdict = {
    "config": config,
    "commit": os.popen("git rev-parse --short HEAD").read().strip(),
    "kills": int(kills),
    "kill_delays_s": [int(x) for x in delays.split()] if delays else [],
    "uninterrupted_s": int(straight_s),
    "episodes": len(ra),
    "episodes_after_kills": len(rb),
    "summary_equal": strip(a) == strip(b),
    "results_equal": ra == rb,
    "delta_books_equal": same_delta,
    "note": "timing fields (model / decide milliseconds, seconds, and each results line's check, which hashes them) differ between runs and are left out of the comparison",
}
tmp = out + ".tmp"
with open(tmp, "w") as f:
    json.dump(verdict, f, indent=2)
    f.write("\n")
os.replace(tmp, out)
print(json.dumps(verdict, indent=2))
sys.exit(0 if verdict["summary_equal"] and verdict["results_equal"] and verdict["delta_books_equal"] else 1)
PY
