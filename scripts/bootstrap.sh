#!/usr/bin/env bash
# Create .venv with Python 3.10 and install the project (idempotent; re-installs when
# pyproject.toml changes). Usage: bash scripts/bootstrap.sh
set -euo pipefail
cd "$(dirname "$0")/.."
want="$(cat .python-version)"
find_python() {
  if command -v pyenv >/dev/null 2>&1 && pyenv prefix "$want" >/dev/null 2>&1; then
    echo "$(pyenv prefix "$want")/bin/python"; return
  fi
  for p in "python${want%.*}" python3.10; do
    if command -v "$p" >/dev/null 2>&1; then command -v "$p"; return; fi
  done
  echo "Python ${want%.*} not found: install it (pyenv install $want)" >&2; exit 1
}
if [ ! -x .venv/bin/python ]; then
  "$(find_python)" -m venv .venv
fi
stamp=.venv/.samil-installed
hash="$(sha256sum pyproject.toml | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$hash" ]; then
  .venv/bin/python -m pip install --quiet --upgrade "pip>=24" 2>&1 | grep -v "^WARNING: Location" || true
  .venv/bin/python -m pip install --quiet -e ".[dev]" 2>&1 | grep -v "^WARNING: Location" || true
  .venv/bin/python -c "import samil_core, safety_gymnasium, torch" 
  echo "$hash" > "$stamp"
fi
