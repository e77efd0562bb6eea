# Two entry points for a fresh machine with Python 3.11:
#   make launch   set up .venv and run a full multi-process JISA session (default scenario)
#   make test     set up .venv with the dev tools and run the test suite
#   make lint     ruff and mypy --strict, as every change must pass them
#   make setup-cluster  the dev tools plus the optional Ray extra (--cluster ray, docs/cluster.md)
#   make pictures the PNGs of the README and docs/ (docs/img/), from real sessions and results
# The first Python >= 3.11 on the PATH (override: make test PYTHON=/path/to/python).
PYTHON ?= $(shell for p in python3.11 python3.12 python3.13 python3; do \
	command -v $$p >/dev/null 2>&1 && \
	$$p -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null && \
	{ echo $$p; break; }; done)
VENV   ?= .venv
BIN    := $(VENV)/bin

.PHONY: setup setup-dev setup-cluster launch test lint pictures

$(BIN)/python:
	@test -n "$(PYTHON)" || { echo "error: no Python >= 3.11 on the PATH (give PYTHON=...)" >&2; exit 2; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# After installing, the SLAM kernels are compiled once into numba's cache.
setup: $(BIN)/python
	$(BIN)/pip install --quiet -e .
	$(BIN)/python -m coordinator.session.precompile

setup-dev: $(BIN)/python
	$(BIN)/pip install --quiet -e '.[dev]'
	$(BIN)/python -m coordinator.session.precompile

# Ray is about 290 MB installed: an extra of its own, not part of setup-dev.
setup-cluster: setup-dev
	$(BIN)/pip install --quiet -e '.[dev,cluster]'

launch: setup
	$(BIN)/jisa launch

test: setup-dev
	$(BIN)/python -m pytest -q

lint: setup-dev
	$(BIN)/ruff check .
	$(BIN)/mypy --strict agents coordinator recorder viewer bus_schema

# Two short sessions and headless Chromium (the system's): about three minutes.
pictures: setup-dev
	$(BIN)/python docs/pictures.py
