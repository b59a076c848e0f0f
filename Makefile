# The two quick-start commands: `make run` (service with the bundled model) and `make test`.
PY := .venv/bin/python
export HF_HUB_OFFLINE := 1
export TRANSFORMERS_OFFLINE := 1

.PHONY: setup browser-deps run test test-all lint format

setup:
	bash scripts/bootstrap.sh

# Chromium (apt) and axe-core (npm) for the dashboard's browser tests; without them those
# tests skip (and fail in CI, where .ci/run installs them).
browser-deps:
	bash scripts/browser_deps.sh

# The service (API + worker) with the bundled model on http://127.0.0.1:8000 (SAMIL_HOST/PORT).
run: setup
	$(PY) -m app.serve

test: setup lint
	$(PY) -m pytest -q -m "not slow"

test-all: setup lint
	$(PY) -m pytest -q

lint: setup
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

format: setup
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .
