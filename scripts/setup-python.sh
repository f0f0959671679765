#!/usr/bin/env bash
# Idempotent set-up of the Python tools in the git-ignored .venv (made with `python3 -m venv` if
# missing), from PyPI:
#   scripts/setup-python.sh test    python/requirements-test.txt: the openpi-style interop peer and
#                                   pytest (small; scripts/setup.sh runs this on every machine)
#   scripts/setup-python.sh [train] python/requirements.txt: the above plus torch, onnx, ... for
#                                   training and exporting the WAM zoo and the monitor
#   scripts/setup-python.sh lerobot python/requirements-lerobot.txt into a venv of its own,
#                                   .venv-lerobot: LeRobot pins a torch (< 2.11) that the project's
#                                   libtorch (2.13) and the train set do not match; the package
#                                   `tempowam` built into .venv (scripts/setup-tempo-py.sh, run
#                                   first) is linked in with a .pth file. scripts/test.sh runs this.
# A set is installed only when its file changed since its last successful install (stamp file
# <venv>/.requirements-<set>.sha256). Safe to run any number of times.
set -euo pipefail
cd "$(dirname "$0")/.."

die() { echo "setup-python: $*" >&2; exit 1; }

set_name=${1:-train}
venv=.venv
case "$set_name" in
    test) req=python/requirements-test.txt; imports="numpy, websockets, msgpack, pytest, ray" ;;
    train) req=python/requirements.txt; imports="torch, onnx, onnxruntime, safetensors, numpy, pyarrow, tqdm, PIL, websockets, msgpack, pytest, ray" ;;
    lerobot) req=python/requirements-lerobot.txt; venv=.venv-lerobot; imports="torch, lerobot.policies.act.modeling_act, gymnasium, pytest" ;;
    *) die "unknown set \`$set_name\`: pick test, train or lerobot" ;;
esac
stamp=$venv/.requirements-$set_name.sha256

[ -f "$req" ] || die "$req not found (run this from a tempowam checkout)"
command -v python3 >/dev/null || die "python3 not found: install Python 3.11 or newer"
python3 -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' \
    || die "python3 is $(python3 -c 'import platform; print(platform.python_version())'): Python 3.11 or newer is needed"
command -v sha256sum >/dev/null || die "sha256sum not found (coreutils)"

if [ ! -x "$venv/bin/python" ]; then
    echo "setup-python: creating $venv"
    python3 -m venv "$venv" \
        || die "python3 -m venv failed: install the venv module (Debian/Ubuntu: apt-get install python3-venv)"
fi

includes=python/requirements-test.txt  # what requirements.txt pulls in with -r
if [ "$set_name" = lerobot ]; then includes=; fi
want=$(cat "$req" $includes | sha256sum | awk '{print $1}')
have=$(cat "$stamp" 2>/dev/null || true)
if [ "$want" != "$have" ]; then
    if [ "$set_name" = lerobot ]; then
        # torch with its CUDA wheels, LeRobot's own dependencies: about 9 GB once installed
        free=$(df -Pm "$venv" | awk 'NR == 2 {print $4}')
        [ "$free" -ge 12000 ] || die "$req needs about 12000 MiB of free disk space and $(pwd) has $free MiB: free some space (an old target directory, say) and run this again"
    fi
    echo "setup-python: installing $req into $venv (from PyPI)"
    "$venv/bin/python" -m pip install --quiet -r "$req" \
        || die "pip install -r $req failed (see the pip output above; is PyPI reachable?)"
    echo "$want" > "$stamp.tmp" && mv "$stamp.tmp" "$stamp"
else
    echo "setup-python: $venv is up to date with $req"
fi

"$venv/bin/python" -c "import $imports" \
    || die "$venv is missing a package from $req: delete $stamp and run this script again"

if [ "$set_name" = lerobot ]; then
    # The package tempowam from .venv's editable build (same CPython, so the same extension module).
    [ -f tempo-py/python/tempowam/__init__.py ] || die "tempo-py/python/tempowam not found (run this from a tempowam checkout)"
    site=$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
    echo "$PWD/tempo-py/python" > "$site/tempowam.pth.tmp" && mv "$site/tempowam.pth.tmp" "$site/tempowam.pth"
    "$venv/bin/python" -c "import tempowam.lerobot" \
        || die "tempowam does not import in $venv: run ./scripts/setup-tempo-py.sh first (it builds the extension module)"
fi
