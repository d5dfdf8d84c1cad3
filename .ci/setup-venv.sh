#!/usr/bin/env bash
# Create (or reuse) the project's virtual environment in .venv and install fdi_ros into it.
# Idempotent: a second run only re-installs the package itself. Then compiles the numba
# kernels once (fdi warm: a few minutes of CPU on a cold cache, about 2 s warm), so that the
# first node start or fdi eval does not sit silent while numba compiles.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${FDI_VENV:-$here/.venv}"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
  "$venv/bin/python" -m pip install --quiet --upgrade pip
fi
stamp="$venv/.fdi-deps-$(sha1sum "$here/setup.py" | cut -c1-12)"
if [ ! -f "$stamp" ]; then
  "$venv/bin/python" -m pip install --quiet -e "$here[test]"
  touch "$stamp"
fi
if [ -z "${FDI_NO_WARM:-}" ]; then
  "$venv/bin/fdi" warm
fi
