# Bootstraps a virtual environment in .venv on first use; every target works on a fresh clone.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test,dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/station start --out out/demo

test: $(STAMP)
	$(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check protocol dpmodel devicesim station tests
	$(BIN)/ruff format --check protocol dpmodel devicesim station tests
	$(BIN)/mypy protocol dpmodel devicesim station
	$(BIN)/lint-imports

bench: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(BIN)/station bench device --json out/bench-device.json

clean:
	rm -rf $(VENV) out .pytest_cache .hypothesis
