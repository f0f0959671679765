#!/usr/bin/env bash
# Regenerates docs/ablation/RESULTS.md, the paper's monitor ablation on the shipped zoo: trains the
# five ablation monitors on zoo/fastwam-s2's features over runs/demos11 (TF = 0, TF = 1, without HCR,
# without the smoothness term, LSTM core; 10 epochs each, the shipped monitor has 20), exports and
# calibrates them, then runs configs/eval-ablation.toml and publishes the page. Needs the
# demonstrations of docs/MONITOR.md (runs/demos11/clean and runs/demos11/randomized). A monitor whose
# folder already holds a calibration is kept, a trained one is exported and calibrated, and
# `tempo eval` resumes, so a rerun after an interruption finishes the missing work only (a training
# interrupted mid-way resumes from its checkpoint). About 60 minutes on 2 cores once built. Set TEMPO to use an already built binary.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${TEMPO:-}" ]; then
    ./scripts/setup.sh
    cargo build --release --locked
    TEMPO=./target/release/tempo
fi
for d in runs/demos11/clean runs/demos11/randomized; do
    [ -d "$d" ] || { echo "ablation: $d is missing: record it first (docs/MONITOR.md, 'Training')" >&2; exit 1; }
done
for v in "tf0 --teacher-forcing 0" "tf1 --teacher-forcing 1" "no-hcr --no-hcr" "no-smooth --no-smooth" "lstm --core lstm"; do
    set -- $v; name=$1; shift
    out=monitors/ablation/rpm-$name
    if [ -f "$out/calibration.json" ]; then
        echo "ablation: $out is trained and calibrated; kept"
        continue
    fi
    if [ ! -f "$out/monitor.json" ]; then
        "$TEMPO" monitor train --dataset runs/demos11/clean --dataset runs/demos11/randomized --wam zoo/fastwam-s2 \
            --variants 1 --epochs 10 --out "$out" --name "rpm-$name" "$@"
    fi
    .venv/bin/python python/export_monitor.py --monitor "$out"
    "$TEMPO" monitor calibrate --monitor "$out" --dataset runs/demos11/clean
done
"$TEMPO" eval --config configs/eval-ablation.toml --out runs/eval-ablation
"$TEMPO" report runs/eval-ablation --publish docs/ablation/RESULTS.md
