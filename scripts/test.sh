#!/usr/bin/env bash
# Every check CI runs: set-up, formatting, lints, all tests (unit, property, golden, integration,
# doc tests), and the examples as smoke tests.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
# LeRobot and the torch it pins, in a venv of their own, for the LeRobot-policy test and example and
# the training tools' tests (the test command's one torch; .venv has none)
./scripts/setup-python.sh lerobot

step() { echo; echo "== $*"; }

step "cargo fmt --check"
cargo fmt --all --check

step "cargo clippy (all targets, warnings are errors)"
cargo clippy --workspace --all-targets --features renderer --locked -- -D warnings
cargo clippy -p tempo-backends --all-targets --features tch,ort,burn,burn-wgpu,fused --locked -- -D warnings

step "cargo test (workspace)"
cargo test --workspace --locked

step "tempo-core builds without its test doubles and with no native crate"
cargo check -p tempo-core --locked
if cargo tree -p tempo-core --edges normal --prefix none | grep -E '^(tch|ort|burn|mujoco)[ -]'; then
    echo "tempo-core must not depend on a native library crate" >&2
    exit 1
fi

step "the CLI builds without the demo feature, and then without tempo-core's test doubles"
cargo check --locked --no-default-features
if cargo tree -p tempowam --no-default-features --edges normal,features | grep 'tempo-core feature "testing"'; then
    echo "only the demo feature may turn on tempo-core's test doubles" >&2
    exit 1
fi

step "model runtimes against PyTorch's outputs, and broken model files (tempo-backends: tch, ort, burn on flex, ndarray and wgpu, fused)"
cargo test --locked -p tempo-backends --features tch,ort,burn,burn-wgpu,fused

step "offscreen rendering (feature renderer, headless EGL), and the image model evaluated on rendered frames"
cargo test --locked -p tempo-adapters --features renderer --test camera
cargo test --locked --features renderer --test eval_images

step "Python: the openpi-style interop peer, the Ray driver of sharded evaluation (pytest)"
# The Ray driver's test runs this build of the binary (target_directory: CARGO_TARGET_DIR may be
# outside the clone).
target_dir=$(cargo metadata --locked --format-version 1 --no-deps | .venv/bin/python -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')
TEMPO_BIN="$target_dir/debug/tempo" .venv/bin/python -B -m pytest -p no:cacheprovider python/tests -q

step "Python: a LeRobot policy as a WAM under Fixed-k and TempoWAM (pytest in .venv-lerobot)"
.venv-lerobot/bin/python -B -m pytest -p no:cacheprovider python/tests-lerobot -q

step "Python: the training tools' action conditioning and flags (pytest in .venv-lerobot, the test command's venv with torch)"
.venv-lerobot/bin/python -B -m pytest -p no:cacheprovider python/tests-torch -q

step "examples (smoke tests)"
.venv/bin/python python/examples/python_wam.py 3
.venv-lerobot/bin/python python/examples/lerobot_policy.py --episodes 2 --task pick_place
TEMPO_BIN="$target_dir/debug/tempo" .venv/bin/python python/examples/ray_sharded_eval.py 2 4
cargo run --locked --example quickstart -- 5
cargo run --locked --example custom_wam -- 3
cargo run --locked --example swap_monitor_backend -- tempo-backends/tests/fixtures/rpm 2
cargo run --locked --features tch,burn-wgpu --example swap_monitor_backend -- tempo-backends/tests/fixtures/rpm-lstm 1
cargo run --locked --example cross_backbone -- 2 reach

step "monitor training on burn-wgpu through the CLI (lavapipe when no GPU driver is present)"
scratch=$(mktemp -d)
cargo run --locked --features tch,burn-wgpu -- demos --out "$scratch/demos" --episodes 20 --task reach --threads 1
cargo run --locked --features tch,burn-wgpu -- monitor train --dataset "$scratch/demos" --wam zoo/fastwam-s \
    --size small --epochs 1 --device burn-wgpu --out "$scratch/monitor" --cache "$scratch/cache"
rm -rf "$scratch"

echo; echo "all checks passed"
