#!/usr/bin/env bash
# Regenerates docs/FRONTIER.md and its figures: configs/eval-frontier.toml (the fixed-k frontier,
# TempoWAM's knob, the learned stand-ins and the privileged planner at four strengths) on both
# evaluation seed ranges (0..=19 and 100000..=100019), then one page with a section per range.
# Each run folder resumes where it stopped; about 35 minutes on 2 cores once built. Extra flags go
# to both `tempo eval` runs (for example --threads 1).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
cargo build --release --locked
./target/release/tempo eval --config configs/eval-frontier.toml --out runs/frontier "$@"
./target/release/tempo eval --config configs/eval-frontier.toml --seed 100000 --out runs/frontier-100000 "$@"
./target/release/tempo report runs/frontier runs/frontier-100000 --publish docs/FRONTIER.md --figures frontier,regime
# The evaluation's targets, met or missed, from the two folders' summary.json (written atomically).
python3 scripts/frontier_targets.py runs/frontier runs/frontier-100000 > docs/frontier/targets.md.tmp
mv docs/frontier/targets.md.tmp docs/frontier/targets.md
