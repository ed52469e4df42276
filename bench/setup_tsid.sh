#!/usr/bin/env bash
# The TSID environment for bench/step.py: tsid 1.10 from PyPI crashes in RobotWrapper here (heap
# corruption); 1.7.1 works with an older Pinocchio, so it lives in its own virtual environment.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv-tsid/bin/python ]; then
  # the interpreter of dynamimic's own environment (setup.sh chose it): both sides run on the same one
  [ -x .venv/bin/python ] || { echo "bench/setup_tsid.sh: run ./setup.sh first (.venv gives the interpreter)" >&2; exit 1; }
  "$(.venv/bin/python -c 'import sys; print(sys._base_executable)')" -m venv .venv-tsid
fi
.venv-tsid/bin/pip install -q "tsid==1.7.1" "pin<3.5" "cmeel-urdfdom<5" "cmeel-tinyxml2<11" example-robot-data numpy
