#!/usr/bin/env bash
# The main job: set up, build, and run a short `tempo eval` on the shipped models (FastWAM-style
# stand-in, fixed-24 vs TempoWAM, 4 tasks, both settings; extra flags are passed on).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
cargo run --release --locked -- eval --config configs/eval-quick.toml --out runs/eval-quick "$@"
