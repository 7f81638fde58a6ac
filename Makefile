# tomoscope: the two set-up commands of the README, and a few helpers.
#   make serve   create .venv, install tomoscope, start the dashboard on the default database
#   make test    install the test dependencies (Debian's Chromium included) and run every test

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
HOST ?= 127.0.0.1
PORT ?= 8000
PYTEST_ARGS ?=

.PHONY: serve test install install-test chromium lint bench clean

# Each step says what it does; pip shows its own progress (a first install takes a minute or
# more), and the warm-up a bar of the kernels it compiles.
$(BIN)/python:
	@echo "make: creating the virtual environment $(VENV)"
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade --progress-bar on pip

install: $(BIN)/python
	@echo "make: installing tomoscope and its dependencies into $(VENV)"
	$(BIN)/pip install --progress-bar on -e .
	@echo "make: compiling the engine's kernels once (tomoscope warm-up)"
	$(BIN)/tomoscope warm-up

install-test: $(BIN)/python
	@echo "make: installing tomoscope with the test dependencies into $(VENV)"
	$(BIN)/pip install --progress-bar on -e ".[test]"
	@echo "make: compiling the engine's kernels once (tomoscope warm-up)"
	$(BIN)/tomoscope warm-up

serve: install
	@echo "make: starting the dashboard on http://$(HOST):$(PORT)/"
	$(BIN)/tomoscope serve --host $(HOST) --port $(PORT)

# Debian's Chromium drives the browser tests (never `playwright install`: it downloads a browser)
chromium:
	@if [ ! -x /usr/bin/chromium ]; then \
		echo "installing Debian's chromium for the browser tests"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; \
	fi

lint: install-test
	$(BIN)/ruff check backend tests benchmarks
	$(BIN)/mypy

test: install-test chromium lint
	$(BIN)/python -m pytest $(PYTEST_ARGS)

bench: install-test
	$(BIN)/pip install --progress-bar on -e ".[test,bench]"
	$(BIN)/python benchmarks/engine.py
	$(BIN)/python benchmarks/build.py
	$(BIN)/python benchmarks/analyses.py
	$(BIN)/python benchmarks/api.py
	$(BIN)/python benchmarks/dashboard.py
	$(BIN)/python benchmarks/engine_k.py
	$(BIN)/python benchmarks/whatif.py
	$(BIN)/python benchmarks/whatif_browser.py
	$(BIN)/python benchmarks/tomo_list.py

clean:
	rm -rf $(VENV) build dist *.egg-info .pytest_cache .mypy_cache .ruff_cache artifacts
