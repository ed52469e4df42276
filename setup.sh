#!/usr/bin/env bash
# Create .venv at the repo root (if missing) and install dynamimic with its test tools into it.
# Safe to run again: when the install is there and nothing it is made from (pyproject.toml, setup.py, the
# compiled modules' sources) has changed since, it does nothing (pip would rebuild the C++ modules, ~1 min).
set -euo pipefail
cd "$(dirname "$0")"
# The interpreter: $PYTHON, else the system's CPython 3.11 where it can make a virtual environment and
# has its C headers (the compiled modules need Python.h; distributions ship them apart, python3.11-dev),
# else python3.11 or python3 on PATH. Distributions build CPython with profile-guided and link-time
# optimisation: the control step, Python between compiled parts, ran 8 % faster on Debian's build than on
# pyenv's default one.
PY=${PYTHON:-}
if [ -z "$PY" ]; then
  usable="import os, sysconfig, venv, ensurepip; assert os.path.isfile(os.path.join(sysconfig.get_paths()['include'], 'Python.h'))"
  for candidate in /usr/bin/python3.11 "$(command -v python3.11)" "$(command -v python3)"; do
    if [ -x "$candidate" ] && "$candidate" -c "$usable" 2>/dev/null; then PY=$candidate; break; fi
  done
  [ -n "$PY" ] || { echo "setup.sh: no Python 3.11 with venv and its C headers found; set PYTHON" >&2; exit 1; }
fi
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
