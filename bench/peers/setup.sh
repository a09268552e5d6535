#!/usr/bin/env bash
# Create the peers' virtual environments beside the repository (bench/peers/.venv-*).
# x-io IMU-Mocap needs Python >= 3.12: set PYTHON312 if python3.12 is not on PATH.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
py312="${PYTHON312:-}"
if [ -z "$py312" ]; then  # the first candidate that really runs (pyenv shims may not)
  for c in python3.13 python3.12 /root/.pyenv/versions/3.1[2-9]*/bin/python3; do
    if "$c" -c 'import sys; assert sys.version_info >= (3, 12)' 2>/dev/null; then py312="$c"; break; fi
  done
fi
if [ -z "$py312" ]; then echo "no Python >= 3.12 found: set PYTHON312" >&2; exit 2; fi
[ -x "$here/.venv-imumocap/bin/python" ] || "$py312" -m venv "$here/.venv-imumocap"
"$here/.venv-imumocap/bin/pip" install -q -r "$here/requirements-imumocap.txt"
[ -x "$here/.venv-opensim/bin/python" ] || python3 -m venv "$here/.venv-opensim"
"$here/.venv-opensim/bin/pip" install -q -r "$here/requirements-opensim.txt"
echo "peers ready: $here/.venv-imumocap $here/.venv-opensim"
