#!/usr/bin/env bash
# The main job: set up, build, and run a short `tempo eval` on the shipped models (FastWAM-style
# stand-in, fixed-24 vs TempoWAM, 4 tasks, both settings; extra flags are passed on).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
# One run folder per version of the config and flags: a rerun resumes (or just reprints) its own run,
# and an edited config starts a fresh one instead of being refused by the resume check.
key=$( { cat configs/eval-quick.toml; printf '%s\n' "$@"; } | sha256sum | cut -c1-12)
cargo run --release --locked -- eval --config configs/eval-quick.toml --out "runs/eval-quick/$key" "$@"
