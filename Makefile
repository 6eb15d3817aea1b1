# Two commands a new user needs: `make demo` and `make test`. Each creates .venv when missing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench lint clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/uavsearch mission --agents 4 --panel A --seed 3 --profile radio --speed 50 --out out/demo

test: lint
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/uavsearch bench

# ruff (lint and format) and a plain mypy, which checks uavsearch with its subpackages sim, cli,
# transport and agents (see [tool.mypy] in pyproject.toml); `make test` runs it first
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

clean:
	rm -rf $(VENV) out .pytest_cache
