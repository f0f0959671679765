#!/usr/bin/env bash
# Idempotent build of the Python package `tempowam` (tempo-py/: pyo3 bindings, built by maturin)
# into the git-ignored .venv, as an editable install of the debug profile that shares target/ with
# cargo. Needs .venv with maturin (scripts/setup-python.sh test) and the native libraries of
# scripts/setup.sh (.deps/mujoco, .deps/onnxruntime). Rebuilds only when the package's inputs changed
# since the last successful build (stamp file .venv/.tempo-py.sha256: the sources of tempo-py and of
# the workspace crates it links, Cargo.lock and the cargo config); safe to run any number of times.
set -euo pipefail
cd "$(dirname "$0")/.."

die() { echo "setup-tempo-py: $*" >&2; exit 1; }

venv=.venv
stamp=$venv/.tempo-py.sha256
[ -x "$venv/bin/maturin" ] || die "$venv/bin/maturin not found: run ./scripts/setup-python.sh test first"
command -v sha256sum >/dev/null || die "sha256sum not found (coreutils)"

want=$(
    git ls-files -co --exclude-standard -- tempo-py tempo-core tempo-backends tempo-adapters stubs \
        Cargo.toml Cargo.lock .cargo/config.toml \
        | grep -v -E '(^|/)tests/' | LC_ALL=C sort | xargs sha256sum | sha256sum | awk '{print $1}'
) || die "cannot list the package's sources (git ls-files): run this from a git checkout of tempowam"
have=$(cat "$stamp" 2>/dev/null || true)
if [ "$want" = "$have" ] && "$venv/bin/python" -c "import tempowam" 2>/dev/null; then
    echo "setup-tempo-py: $venv has tempowam, up to date with tempo-py/"
    exit 0
fi

echo "setup-tempo-py: building tempowam (tempo-py/, debug profile) into $venv with maturin"
# --locked keeps Cargo.lock as it is; the package's dependencies (numpy, gymnasium) come pinned
# from python/requirements-test.txt, so pip finds them installed.
"$venv/bin/maturin" develop --manifest-path tempo-py/Cargo.toml --locked \
    || die "maturin develop failed (see its output above)"
"$venv/bin/python" -c "import tempowam" \
    || die "tempowam was built but does not import (see the error above)"
echo "$want" > "$stamp.tmp" && mv "$stamp.tmp" "$stamp"
echo "setup-tempo-py: tempowam $("$venv/bin/python" -c 'import tempowam; print(tempowam.__version__)') installed into $venv"
