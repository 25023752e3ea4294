#!/usr/bin/env bash
# Create .venv (Python 3.12.1, pinned in .python-version) and install fp2 + its dev tools when missing or stale:
# first the exact tested set (requirements.lock), then fp2 itself and the example adapter without resolving
# dependencies again, so every venv made from the same commit holds the same packages.
# Sourced by scripts/main.sh and scripts/test.sh; safe to run on its own.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
STAMP="$VENV/.fp2-install-stamp"
WANT="$(cat "$ROOT/pyproject.toml" "$ROOT/setup.py" "$ROOT/requirements.lock" \
  "$ROOT/examples/fp2-example-adapter/pyproject.toml" "$ROOT/examples/fp2-example-task/pyproject.toml" \
  | sha256sum | cut -d' ' -f1)"

find_python() {
  local want
  want="$(cat "$ROOT/.python-version")"
  if command -v pyenv >/dev/null 2>&1 && PYENV_VERSION="$want" pyenv which python >/dev/null 2>&1; then
    PYENV_VERSION="$want" pyenv which python
  elif command -v "python${want%.*}" >/dev/null 2>&1; then
    command -v "python${want%.*}"
  else
    echo "bootstrap: Python $want not found (install it with pyenv, or put python${want%.*} on PATH)" >&2
    return 1
  fi
}

if [[ ! -x "$VENV/bin/python" ]]; then
  PY="$(find_python)"
  echo "bootstrap: creating $VENV with $PY" >&2
  "$PY" -m venv "$VENV"
fi
if [[ ! -f "$STAMP" || "$(cat "$STAMP")" != "$WANT" ]]; then
  echo "bootstrap: installing fp2 into $VENV (first run downloads torch/lerobot, a few minutes)" >&2
  "$VENV/bin/python" -m pip install -q --upgrade pip
  "$VENV/bin/python" -m pip install -q -r "$ROOT/requirements.lock"
  "$VENV/bin/python" -m pip install -q --no-deps -e "$ROOT"
  # The stand-alone example adapter plugin: installed like a third party would, found via its entry point.
  "$VENV/bin/python" -m pip install -q --no-deps -e "$ROOT/examples/fp2-example-adapter"
  # The example task plugin (the second plugin kind), installed the same way.
  "$VENV/bin/python" -m pip install -q --no-deps -e "$ROOT/examples/fp2-example-task"
  echo "$WANT" > "$STAMP"
fi
