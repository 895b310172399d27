# Every target installs what it needs on a fresh machine (Python 3.11 + pip), once:
# the stamp is rebuilt only when pyproject.toml or constraints.txt change.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
PROFILE ?= sim

.PHONY: demo test bench paper up down lint install

install: $(STAMP)

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml constraints.txt | $(BIN)/python
	$(BIN)/python -m pip install --disable-pip-version-check -c constraints.txt -e '.[dev]'
	touch $@

test: $(STAMP)
	$(BIN)/pytest tests

lint: $(STAMP)
	$(BIN)/ruff check shared services sim experiments tests
	$(BIN)/mypy

demo: $(STAMP)
	$(BIN)/edgetrace run --stimulus circle --step 5 --taps-per-line 21 --out results/demo

bench: $(STAMP)
	$(BIN)/edgetrace bench --out results/bench $(if $(ONLY),--only $(ONLY))

paper: $(STAMP)
	$(BIN)/edgetrace paper --out results/paper

up: $(STAMP)
	$(BIN)/edgetrace up --profile $(PROFILE)

down: $(STAMP)
	$(BIN)/edgetrace down

chaos: $(STAMP) ; $(BIN)/python -m services.chaos --out results/chaos
