#!/usr/bin/env bash
# Creates .venv and installs the project with its test and render extras.
# torch is installed first, by exact version, unless the venv already has it: where the
# index offers a CPU wheel for that pin (as on the CI machines) pip takes it; elsewhere
# install the CPU build first (README, "Two commands").
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -c "import torch" 2>/dev/null || .venv/bin/python -m pip install --quiet torch==2.13.0
.venv/bin/python -m pip install --quiet -e ".[test,render]"
