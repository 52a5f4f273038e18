# Two commands on a fresh machine: `make demo` (the main job) and `make test` (the tests).
# Each bootstraps .venv from pyproject.toml first. TORCH picks the torch build (CPU by default).
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
TORCH ?= torch==2.13.0
STAMP := $(VENV)/.installed

.PHONY: setup constraints chromium demo test test-fast lint bench clean

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q "$(TORCH)"
	$(BIN)/python -m pip install -q -c constraints.txt -e ".[dev]"
	touch $(STAMP)

setup: $(STAMP)

# Pin constraints.txt to what .venv has now (after changing a dependency in pyproject.toml).
constraints: $(STAMP)
	$(BIN)/python tools/pin_constraints.py >/dev/null

# The report test renders the HTML report in headless Chromium (Debian's package). Installed
# once, where it is missing and we may (root with apt-get); elsewhere that one test is skipped.
chromium:
	@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; } || \
	  echo "chromium not installed: the report's browser test will be skipped"

demo: setup
	$(BIN)/nav2goal demo

test: setup chromium
	$(BIN)/python -m pytest -n 2 -m "slow or not slow" --timeout 600

test-fast: setup
	$(BIN)/python -m pytest -n 2 -m "not slow"

lint: setup
	$(BIN)/ruff check pipelines storage tests bench tools
	$(BIN)/ruff format --check pipelines storage tests bench tools
	$(BIN)/mypy

bench: setup
	for b in bench/bench_*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
