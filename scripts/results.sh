#!/usr/bin/env bash
# Regenerates docs/RESULTS.md: the full config on both evaluation seed ranges (0..=49 and
# 100000..=100049), then one page with a section per range. Each run folder resumes where it
# stopped, so a rerun after an interruption finishes the missing episodes only; about 11 minutes
# on 2 cores once built. Extra flags go to both `tempo eval` runs (for example --threads 1).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
cargo build --release --locked
./target/release/tempo eval --config configs/eval-full.toml --out runs/eval-full "$@"
./target/release/tempo eval --config configs/eval-full.toml --seed 100000 --out runs/eval-full-100000 "$@"
./target/release/tempo report runs/eval-full runs/eval-full-100000 --publish docs/RESULTS.md
