# qftlab — the two newcomer commands are `make run` and `make test` (see README.md).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
# Test processes (pytest-xdist). Three on this 2-core box: much of the suite waits on real
# processes and paced real-time runs rather than computing (one process: 35 min; three:
# 16.5-21.5 min, using 1.4 of the 2 cores on average; four gained nothing on a busy box: 28.7).
TEST_WORKERS ?= 3
STAMP := $(VENV)/.installed

.PHONY: run test lint venv bench clean system-deps

$(STAMP): requirements.lock pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -r requirements.lock
	$(BIN)/pip install -q --no-deps -e .
	touch $(STAMP)

venv: $(STAMP)

## Set up and start the whole service on the embedded defaults (SQLite, simulated rig).
run: $(STAMP)
	$(BIN)/qftlab serve

lint: $(STAMP)
	$(BIN)/ruff check .

## What the suite needs from the system (Chromium, Postgres client; starts a stopped local Postgres).
system-deps:
	bash scripts/system-deps.sh

## Lint, then the whole test suite (installs what a fresh machine lacks first).
test: $(STAMP) system-deps
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS)

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache
