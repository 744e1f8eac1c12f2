#!/usr/bin/env bash
# Create .venv and install arm_imitation with pinned dependencies; torch is always the CPU build.
#
#   bash tools/setup.sh            # the package, its tests, the dm_control environment and the paper tools
#   EXTRAS=env bash tools/setup.sh # only the package and the dm_control environment (EXTRAS= : the package alone)
#
# Environment: PYTHON (interpreter for the venv; default python3, else python3.12 / python3.11),
# TORCH_INDEX_URL (the CPU wheel index; default the PyTorch CPU index, empty: skip it), EXTRAS
# (default dev), INSTALLER (uv or pip; default uv when `uv` is on PATH, else pip).
# torch comes first and alone, so no resolver can pick a CUDA build: an installed 2.13.0 is kept;
# else a wheel that pip finds locally (its find-links) is used; else the CPU index, when it answers
# within 5 s; else the plain pin from the default index (CPU on macOS and Windows; on Linux PyPI's
# wheel is the CUDA build, which the script says).
set -euo pipefail
cd "$(dirname "$0")/.."
TORCH_PIN="torch==2.13.0"
TORCH_INDEX_URL="${TORCH_INDEX_URL-https://download.pytorch.org/whl/cpu}"
EXTRAS="${EXTRAS-dev}"

pick_python() {
    for py in ${PYTHON:-} python3 python3.12 python3.11; do
        if command -v "$py" >/dev/null 2>&1 &&
            "$py" -c 'import sys; sys.exit(not (3, 11) <= sys.version_info[:2] < (3, 15))' 2>/dev/null; then
            echo "$py"
            return
        fi
    done
    echo "setup.sh: need Python 3.11 to 3.14 (set PYTHON=...)" >&2
    exit 1
}

if [ ! -x .venv/bin/python ]; then
    "$(pick_python)" -m venv .venv
fi
py=.venv/bin/python
pip=("$py" -m pip install -q --disable-pip-version-check)

has_torch() {
    "$py" -c 'import importlib.metadata as m, sys; sys.exit(m.version("torch").split("+")[0] != "2.13.0")' 2>/dev/null
}
index_answers() {
    "$py" -c 'import sys, urllib.request; urllib.request.urlopen(sys.argv[1].rstrip("/") + "/torch/", timeout=5)' \
        "$1" 2>/dev/null
}

if has_torch; then
    :
elif "${pip[@]}" --no-index --no-deps "$TORCH_PIN" 2>/dev/null; then
    : # a local wheel; its dependencies come with the package below
elif [ -n "$TORCH_INDEX_URL" ] && index_answers "$TORCH_INDEX_URL"; then
    "${pip[@]}" --index-url "$TORCH_INDEX_URL" "$TORCH_PIN"
else
    echo "setup.sh: ${TORCH_INDEX_URL:-no CPU index} not reachable; installing $TORCH_PIN from the default index" >&2
    [ "$(uname -s)" = Linux ] && echo "setup.sh: warning: on Linux that is the CUDA build (several GB)" >&2
    "${pip[@]}" "$TORCH_PIN"
fi

target="."
[ -n "$EXTRAS" ] && target=".[$EXTRAS]"
installer="${INSTALLER:-$(command -v uv >/dev/null 2>&1 && echo uv || echo pip)}"
if [ "$installer" = uv ]; then
    uv pip install -q --python "$py" -e "$target"
else
    "${pip[@]}" -e "$target"
fi
