# Two entry points for a fresh machine with Python 3.11:
#   make launch   set up .venv and run a full multi-process JISA session (default scenario)
#   make test     set up .venv with the dev tools and run the test suite
#   make lint     ruff and mypy --strict, as every change must pass them
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin

.PHONY: setup setup-dev launch test lint

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# After installing, the SLAM kernels are compiled once into numba's cache.
setup: $(BIN)/python
	$(BIN)/pip install --quiet -e .
	$(BIN)/python -m coordinator.session.precompile

setup-dev: $(BIN)/python
	$(BIN)/pip install --quiet -e '.[dev]'
	$(BIN)/python -m coordinator.session.precompile

launch: setup
	$(BIN)/jisa launch

test: setup-dev
	$(BIN)/python -m pytest -q

lint: setup-dev
	$(BIN)/ruff check .
	$(BIN)/mypy --strict agents coordinator recorder viewer bus_schema
