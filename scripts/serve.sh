#!/usr/bin/env bash
# Start the SAMIL service (API + worker) with the bundled model. Usage: scripts/serve.sh [--host H]
set -euo pipefail
cd "$(dirname "$0")/.."
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1
exec "${PYTHON:-.venv/bin/python}" -m app.serve "$@"
