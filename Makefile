# Two commands on a fresh clone:  `make replay` (the main job) and `make test`.
# Each creates .venv and installs the project (CPU torch 2.13.0, pinned in pyproject.toml) first.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install replay test lint bench fidelity

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade --quiet pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

## The main job: 50 test days of every policy on the embedded service, printing the comparison.
replay: $(STAMP)
	$(BIN)/sim_client replay --days 50 --jobs 2

## The test suite (what CI runs).
test: $(STAMP)
	$(BIN)/pytest

lint: $(STAMP)
	$(BIN)/ruff check app sim_client tests benchmarks
	$(BIN)/ruff format --check app sim_client tests benchmarks
	$(BIN)/mypy

## Benchmarks (not part of the tests): figures printed on stdout.
bench: $(STAMP)
	$(BIN)/python benchmarks/enumeration.py
	$(BIN)/python benchmarks/greedy_day.py
	$(BIN)/python benchmarks/ilp_solve.py

## Fidelity against the authors' recorded days (needs ../shared/data/authors-baseline).
fidelity: $(STAMP)
	$(BIN)/python benchmarks/fidelity.py --days 100 --jobs 2
