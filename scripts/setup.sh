#!/usr/bin/env bash
# Idempotent set-up of everything tempowam needs beyond a Rust toolchain and python3.
# Safe to run any number of times; installs only into git-ignored folders of this repository
# (.deps/ for native libraries, .venv/ for Python tools), only from the package registries.
set -euo pipefail
cd "$(dirname "$0")/.."

die() { echo "setup: $*" >&2; exit 1; }

command -v cargo >/dev/null || die "cargo not found: install Rust 1.95 or newer with rustup"
command -v python3 >/dev/null || die "python3 not found: install Python 3.11 or newer"

rust_version=$(rustc --version | awk '{print $2}')
rust_minor=$(echo "$rust_version" | cut -d. -f2)
[ "$(echo "$rust_version" | cut -d. -f1)" -ge 1 ] && [ "$rust_minor" -ge 95 ] \
    || die "rustc $rust_version is too old: tempowam needs 1.95 or newer (rustup update)"

mkdir -p .deps
# Native pieces join here as the features that need them land, each as its own idempotent step
# (skip when the pinned file is already in .deps/, else fetch from PyPI or Debian):
#   MuJoCo 3.17.0 (feature `mujoco`), libtorch 2.13.0 (`tch`), onnxruntime 1.31.1 (`ort`),
#   Mesa lavapipe Vulkan (`burn-wgpu` on CPU).
echo "setup: rustc $rust_version, $(python3 --version); nothing native needed by the default features"
