#!/usr/bin/env bash
# Create .venv at the repo root (if missing) and install dynamimic with its test tools into it.
# Safe to run again: when the install is there and nothing it is made from (pyproject.toml, setup.py, the
# compiled modules' sources) has changed since, it does nothing (pip would rebuild the C++ modules, ~1 min).
set -euo pipefail
cd "$(dirname "$0")"
PY=${PYTHON:-$(command -v python3.11 || command -v python3)}
STAMP=.venv/.dynamimic-installed
if [ -f "$STAMP" ] && [ -z "$(find pyproject.toml setup.py src/dynamimic/*/native -newer "$STAMP" -print -quit)" ] \
   && .venv/bin/python -c "import dynamimic.hqp._cascade, dynamimic.control._rows" 2>/dev/null; then
  exit 0
fi
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -e ".[test]"
touch "$STAMP"
