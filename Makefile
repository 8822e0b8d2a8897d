# e2m2: every target that makes something is a real file, so `make` is incremental.
SHELL := /bin/bash
.DEFAULT_GOAL := help

PYTHON_BASE ?= python3
VENV        := .venv
PY          := $(VENV)/bin/python
STAMP       := $(VENV)/.installed
KERNEL      := $(VENV)/share/jupyter/kernels/e2m2/kernel.json

PROFILE     ?= paper
RESULTS     ?= results
ENV_NAME    ?= Ant-2x4

.PHONY: help setup test lint lab bench lock clean-venv

help: ## list the targets
	@grep -hE '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | sed -e 's/:.*## /\t/' | column -t -s $$'\t'

# --- environment -------------------------------------------------------------
# The venv is rebuilt only when environment.lock (or pyproject.toml) is newer than it.
$(STAMP): environment.lock pyproject.toml
	@test -x $(PY) || $(PYTHON_BASE) -m venv $(VENV)
	$(PY) -m pip install --quiet --no-deps -r environment.lock
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	@touch $@

$(KERNEL): $(STAMP)
	$(PY) -m ipykernel install --prefix $(abspath $(VENV)) --name e2m2 --display-name "Python (e2m2)" > /dev/null
	@touch $@

setup: $(STAMP) $(KERNEL) ## build .venv from environment.lock and register the `e2m2` Jupyter kernel

lint: setup ## ruff check
	$(VENV)/bin/ruff check e2m2 tests

test: setup ## setup + ruff + pytest
	$(VENV)/bin/ruff check e2m2 tests
	$(VENV)/bin/python -m pytest -q tests

lab: setup ## open JupyterLab on notebooks/ with the e2m2 kernel
	$(VENV)/bin/jupyter lab notebooks/

bench: setup ## benchmarks (one core): env, eval, train -> results/bench/*.csv
	$(PY) -m e2m2 bench env
	$(PY) -m e2m2 bench eval
	$(PY) -m e2m2 bench train

lock: ## re-resolve requirements.in into environment.lock (in a throw-away venv)
	rm -rf .lock-venv && $(PYTHON_BASE) -m venv .lock-venv
	.lock-venv/bin/pip install --quiet -r requirements.in
	.lock-venv/bin/pip freeze --all --exclude-editable | grep -v "^pip==" | sed -e 's/^torch==\(.*\)+cpu$$/torch==\1/' > environment.lock
	rm -rf .lock-venv
	@echo "environment.lock: $$(grep -c '==' environment.lock) packages pinned"

clean-venv: ## remove .venv
	rm -rf $(VENV)
