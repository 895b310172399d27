# Every target installs what it needs on a fresh machine (Python 3.11 + pip), once:
# the stamp is rebuilt only when pyproject.toml or constraints.txt change.
# Python 3.11 is required (pyproject.toml: requires-python). PYTHON names the interpreter that makes .venv
# (make PYTHON=python3.11); a .venv made with another Python is rebuilt with it.

PYTHON ?= python3
PY_WANT := 3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
VENV_OK := $(VENV)/.python-$(PY_WANT)
PROFILE ?= sim
IS_WANTED := import sys; sys.exit(sys.version_info[:2] != tuple(map(int, "$(PY_WANT)".split("."))))

.PHONY: demo test bench paper up down status chaos lint install

install: $(STAMP)

# the venv, checked once: made with Python $(PY_WANT), else rebuilt (a prerequisite of the stamp, so a
# rebuilt venv is installed into again)
$(VENV_OK):
	@$(PYTHON) -c '$(IS_WANTED)' 2>/dev/null || { \
	  echo "edgetrace needs Python $(PY_WANT) (pyproject.toml: requires-python >=3.11,<3.12), but" \
	       "PYTHON=$(PYTHON) is $$($(PYTHON) --version 2>&1 || echo 'not found'). Install Python $(PY_WANT)" \
	       "and run e.g. 'make PYTHON=python$(PY_WANT) $(MAKECMDGOALS)'." >&2; exit 1; }
	@if { [ -e $(BIN)/python ] || [ -L $(BIN)/python ]; } && ! $(BIN)/python -c '$(IS_WANTED)' 2>/dev/null; then \
	  echo "$(VENV) was made with $$($(BIN)/python --version 2>&1 || echo 'a Python that no longer runs')," \
	       "not Python $(PY_WANT): rebuilding it with $(PYTHON)" >&2; \
	  rm -rf $(VENV); fi
	@[ -e $(BIN)/python ] || $(PYTHON) -m venv $(VENV)
	@touch $@

$(STAMP): pyproject.toml constraints.txt $(VENV_OK)
	$(BIN)/python -m pip install --disable-pip-version-check -c constraints.txt -e '.[dev]'
	touch $@

test: $(STAMP)
	$(BIN)/pytest tests

lint: $(STAMP)
	$(BIN)/ruff check edgetrace/__init__.py shared services sim experiments tests
	$(BIN)/mypy

# demo: the circle on the stack at 127.0.0.1:7447 (make up) if one answers, else on a local stack of its own;
# PORT=N for a stack started with make up PORT=N (edgetrace up --port N)
demo: $(STAMP)
	$(BIN)/edgetrace run --stimulus circle --step 5 --taps-per-line 21 --fresh --out results/demo$(if $(PORT), --connect tcp/127.0.0.1:$(PORT))

bench: $(STAMP)
	$(BIN)/edgetrace bench --out results/bench $(if $(ONLY),--only $(ONLY))

paper: $(STAMP)
	$(BIN)/edgetrace paper --out results/paper

up: $(STAMP)
	$(BIN)/edgetrace up --profile $(PROFILE)$(if $(PORT), --port $(PORT))

down: $(STAMP)
	$(BIN)/edgetrace down $(if $(NAME),--name $(NAME))

status: $(STAMP)
	$(BIN)/edgetrace status

chaos: $(STAMP)
	$(BIN)/python -m edgetrace.services.chaos --out results/chaos
