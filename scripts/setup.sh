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

# pip keeps no cache and unpacks into a scratch folder under .deps (the same disk as the result,
# removed on exit), so a wheel is stored once while it is installed; each step first checks the
# free space it needs.
export PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_ROOT_USER_ACTION=ignore
TMPDIR=$(mktemp -d "$PWD/.deps/tmp.XXXXXX")
export TMPDIR
trap 'rm -rf "$TMPDIR"' EXIT
need_space() { # need_space MiB what
    local free
    free=$(df -Pm .deps | awk 'NR == 2 {print $4}')
    [ "$free" -ge "$1" ] || die "$2 needs about $1 MiB of free disk space and $(pwd) has $free MiB: free some space (an old target directory, say) and run this again"
}

# MuJoCo 3.17.0 (feature `mujoco`, on by default in the `tempo` binary): the shared library from the
# PyPI wheel `mujoco==3.17.0` (no Python import), into .deps/mujoco with a libmujoco.so symlink.
MUJOCO_VERSION=3.17.0
mj_dir=.deps/mujoco
if [ ! -f "$mj_dir/libmujoco.so.$MUJOCO_VERSION" ] || [ ! -L "$mj_dir/libmujoco.so" ]; then
    echo "setup: installing MuJoCo $MUJOCO_VERSION into $mj_dir (from PyPI)"
    need_space 100 "MuJoCo $MUJOCO_VERSION"
    tmp=$(mktemp -d)
    python3 -m pip download --quiet --no-deps --only-binary=:all: "mujoco==$MUJOCO_VERSION" -d "$tmp" \
        || die "cannot download the mujoco==$MUJOCO_VERSION wheel from PyPI (pip download failed)"
    mkdir -p "$mj_dir"
    python3 - "$tmp" "$mj_dir" "$MUJOCO_VERSION" <<'PY'
import glob, os, sys, zipfile
tmp, out, version = sys.argv[1:]
wheel = glob.glob(os.path.join(tmp, "mujoco-*.whl"))[0]
name = f"libmujoco.so.{version}"
with zipfile.ZipFile(wheel) as z:
    data = z.read(f"mujoco/{name}")
part = os.path.join(out, name + ".part")
with open(part, "wb") as f:
    f.write(data)
os.replace(part, os.path.join(out, name))
PY
    ln -sfn "libmujoco.so.$MUJOCO_VERSION" "$mj_dir/libmujoco.so"
fi

# Headless EGL through Mesa (feature `renderer`, which the test command exercises): Debian's
# packages, installed only when the libraries are missing.
if ! ldconfig -p 2>/dev/null | grep -q 'libEGL_mesa.so.0'; then
    if command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]; then
        echo "setup: installing Mesa EGL (libegl1 libegl-mesa0 libgl1-mesa-dri) from Debian's packages"
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null \
            || die "cannot install Mesa EGL with apt-get (needed by the renderer feature and its test)"
    else
        echo "setup: warning: Mesa EGL (libEGL_mesa.so.0) is missing; install libegl1 libegl-mesa0 libgl1-mesa-dri for the renderer feature" >&2
    fi
fi

# libtorch 2.13.0 (feature `tch`; tch 0.26 binds exactly this version): the C++ libraries and headers
# of the PyPI wheel `torch==2.13.0` plus the two CUDA runtime wheels its libraries link against, pip
# installed with --no-deps into .deps/libtorch (no Python import; LIBTORCH=.deps/libtorch/torch, set
# in .cargo/config.toml). Installed into a scratch folder and renamed into place once complete.
TORCH_VERSION=2.13.0
torch_dir=.deps/libtorch
torch_marker="$torch_dir/.tempowam-torch-$TORCH_VERSION"
if [ ! -f "$torch_marker" ]; then
    echo "setup: installing libtorch $TORCH_VERSION into $torch_dir (from PyPI; about 1.2 GB once installed)"
    need_space 3500 "libtorch $TORCH_VERSION (a 0.9 GB wheel unpacked to 1.2 GB)"
    rm -rf "$torch_dir.part"
    python3 -m pip install --quiet --no-deps --only-binary=:all: \
        --target "$torch_dir.part" "torch==$TORCH_VERSION" nvidia-cuda-runtime==13.0.96 nvidia-cuda-cupti==13.0.85 \
        || die "cannot install the torch==$TORCH_VERSION wheel from PyPI (pip install --target failed)"
    [ -f "$torch_dir.part/torch/lib/libtorch_cpu.so" ] && [ -d "$torch_dir.part/torch/include/torch" ] \
        || die "the torch==$TORCH_VERSION wheel has no torch/lib/libtorch_cpu.so or torch/include/torch"
    touch "$torch_dir.part/.tempowam-torch-$TORCH_VERSION"
    rm -rf "$torch_dir"
    mv "$torch_dir.part" "$torch_dir"
fi

# ONNX Runtime 1.31.1 (feature `ort`, loaded at run time): the shared library from the PyPI wheel
# `onnxruntime==1.31.1` (no Python import), into .deps/onnxruntime.
ORT_VERSION=1.31.1
ort_dir=.deps/onnxruntime
if [ ! -f "$ort_dir/libonnxruntime.so.$ORT_VERSION" ]; then
    echo "setup: installing ONNX Runtime $ORT_VERSION into $ort_dir (from PyPI)"
    need_space 200 "ONNX Runtime $ORT_VERSION"
    tmp_ort=$(mktemp -d)
    python3 -m pip download --quiet --no-deps --only-binary=:all: \
        "onnxruntime==$ORT_VERSION" -d "$tmp_ort" \
        || die "cannot download the onnxruntime==$ORT_VERSION wheel from PyPI (pip download failed)"
    mkdir -p "$ort_dir"
    python3 - "$tmp_ort" "$ort_dir" "$ORT_VERSION" <<'PY'
import glob, os, sys, zipfile
tmp, out, version = sys.argv[1:]
wheel = glob.glob(os.path.join(tmp, "onnxruntime-*.whl"))[0]
name = f"libonnxruntime.so.{version}"
with zipfile.ZipFile(wheel) as z:
    data = z.read(f"onnxruntime/capi/{name}")
part = os.path.join(out, name + ".part")
with open(part, "wb") as f:
    f.write(data)
os.replace(part, os.path.join(out, name))
PY
fi

# Vulkan on the CPU through Mesa's lavapipe (feature `burn-wgpu`, which the test command runs on it
# when no GPU driver is present): Debian's packages, installed only when they are missing.
if ! ldconfig -p 2>/dev/null | grep -q 'libvulkan.so.1' || ! ls /usr/share/vulkan/icd.d/lvp_icd.*.json >/dev/null 2>&1; then
    if command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]; then
        echo "setup: installing Vulkan with lavapipe (libvulkan1 mesa-vulkan-drivers) from Debian's packages"
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libvulkan1 mesa-vulkan-drivers >/dev/null \
            || die "cannot install libvulkan1 mesa-vulkan-drivers with apt-get (needed by the burn-wgpu feature and its test)"
    else
        echo "setup: warning: Vulkan (libvulkan.so.1 with Mesa's lavapipe) is missing; install libvulkan1 mesa-vulkan-drivers for the burn-wgpu feature" >&2
    fi
fi

# The Python the tests need (the openpi-style interop peer and pytest; no torch) in .venv. The
# training tools are the larger set of `scripts/setup-python.sh train`.
./scripts/setup-python.sh test
./scripts/setup-tempo-py.sh

echo "setup: rustc $rust_version, $(python3 --version), MuJoCo $MUJOCO_VERSION in $mj_dir, libtorch $TORCH_VERSION in $torch_dir, ONNX Runtime $ORT_VERSION in $ort_dir"
