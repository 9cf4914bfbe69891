#!/usr/bin/env bash
# Idempotent set-up shared by scripts/run and scripts/test: a virtual environment in .venv
# (or $DGMEM_VENV) with dgmem and its test extras installed in editable mode.
#
# torch is installed first and pinned (DGMEM_TORCH, default torch==2.13.0): on our machines
# that is a CPU build on local disk; letting pip resolve plain "torch" would pull a multi-GB
# CUDA build. Re-running is cheap: the install is redone only when pyproject.toml changed.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
VENV=${DGMEM_VENV:-$ROOT/.venv}
PYTHON=${PYTHON:-python3}

if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating virtual environment $VENV" >&2
  "$PYTHON" -m venv "$VENV"
fi
stamp="$VENV/.dgmem-installed"
want=$(sha256sum "$ROOT/pyproject.toml" | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ] || ! "$VENV/bin/python" -c "import dgmem.cli" 2>/dev/null; then
  if ! "$VENV/bin/python" -c "import torch" 2>/dev/null; then
    echo "setup: installing ${DGMEM_TORCH:-torch==2.13.0}" >&2
    "$VENV/bin/python" -m pip install -q "${DGMEM_TORCH:-torch==2.13.0}"
  fi
  echo "setup: installing dgmem (editable) and its test extras" >&2
  "$VENV/bin/python" -m pip install -q -e "$ROOT[test]"
  echo "$want" > "$stamp"
fi
