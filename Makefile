# Quick start: `make demo` (train the default agent on CPU) and `make test` (the suite).
# Each bootstraps .venv with nothing but Python >= 3.11 on the machine.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip --disable-pip-version-check -q
# --no-compile: no .pyc for every file of every package at install time (more than half of a fresh
# install's 80 s on 2 cores); Python writes them on first import, for the modules it imports.
INSTALL := $(PIP) install --no-compile
# Workers for the test suite (pytest-xdist); CI machines have 2 cores.
JOBS   ?= 2

.PHONY: demo test test-all lint bench docs clean venv

$(VENV)/bin/python:
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "jaxrl_ag needs Python >= 3.11, found " + sys.version.split()[0]'
	$(PYTHON) -m venv $(VENV)
	$(INSTALL) --upgrade pip

# One stamp per extra set, rebuilt when pyproject.toml changes.
$(VENV)/.stamp-demo: pyproject.toml | $(VENV)/bin/python
	$(INSTALL) -e '.[viz,ckpt]'
	@touch $@

$(VENV)/.stamp-dev: pyproject.toml | $(VENV)/bin/python
	$(INSTALL) -e '.[dev]'
	@touch $@ $(VENV)/.stamp-demo

$(VENV)/.stamp-peers: pyproject.toml | $(VENV)/.stamp-dev
	$(INSTALL) -e '.[dev,peers]'
	@touch $@

venv: $(VENV)/.stamp-dev

demo: $(VENV)/.stamp-demo
	$(PY) -m jaxrl_ag.cli demo

# The suite CI runs; `test-all` adds the tests marked slow (MJX reference agreement over thousands of states,
# every MJX env through the command line), which compile for minutes each on a 2-core CPU, and the
# third-party trainers of the `peers` extra (Stable-Baselines3 on the gymnasium adapter).
test: $(VENV)/.stamp-dev
	$(PY) -m pytest -q -n $(JOBS) --dist loadgroup -m "not slow" --durations=25 tests

test-all: $(VENV)/.stamp-peers
	$(PY) -m pytest -q -n $(JOBS) --dist loadgroup tests

lint: $(VENV)/.stamp-dev
	$(PY) -m ruff check jaxrl_ag tests benchmarks

bench: $(VENV)/.stamp-dev
	$(PY) benchmarks/throughput.py

$(VENV)/.stamp-docs: pyproject.toml | $(VENV)/bin/python
	$(INSTALL) -e '.[docs]'
	@touch $@

# The documentation site, into site/ (any warning fails the build).
docs: $(VENV)/.stamp-docs
	$(PY) -m mkdocs build --strict --site-dir site

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache site
