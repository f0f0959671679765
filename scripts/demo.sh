#!/usr/bin/env bash
# The main job: set up, build, and run `tempo demo` on the embedded default (extra flags are passed on).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
cargo run --release --locked -- demo "$@"
