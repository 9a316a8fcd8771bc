# pam-cosim: the two commands of the README.
#   make run   - create .venv if missing, install, build the FMUs whose sources changed, run the default scenario
#   make test  - create/update .venv, install, build the FMUs, run the whole test suite
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test build venv clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[test,interop]"
	touch $(STAMP)

venv: $(STAMP)

build: venv
	$(BIN)/pamcosim build --changed

run: build
	$(BIN)/pamcosim run --out runs/default

test: build
	$(BIN)/python -m pytest -q

clean:
	rm -rf build runs
