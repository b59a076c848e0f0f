# The two quick-start commands: `make run` (service with the bundled model) and `make test`.
PY := .venv/bin/python
export HF_HUB_OFFLINE := 1
export TRANSFORMERS_OFFLINE := 1

.PHONY: setup run test test-all lint format

setup:
	bash scripts/bootstrap.sh

run: setup
	$(PY) -m samil_core.demo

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
