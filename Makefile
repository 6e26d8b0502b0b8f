# Two commands do all set-up on a machine that has only Python 3.11 and pip:
#   make reproduce   runs the main job (creates .venv on first use)
#   make test        runs the whole test suite (creates .venv on first use)
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: reproduce test lint warm clean

# pip byte-compiles what it installs one file at a time, two thirds of the install's time on 2
# cores; compileall does it on every core (-j 0), for anchorcov's sources too, which no import
# writes where PYTHONDONTWRITEBYTECODE is set. Then the kernels are compiled ahead (`anchorcov
# warm`, on every core), so that the first `make reproduce` or `make test` finds the kernel
# cache warm. Both are only optimisations: if one fails, the commands compile what they need
# themselves (and the tests say what is wrong).
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --no-compile --upgrade pip
	$(BIN)/python -m pip install --quiet --no-compile -e '.[test]'
	-$(BIN)/python -m compileall -qq -j 0 $(VENV)/lib src
	-$(BIN)/anchorcov warm --quiet
	touch $(STAMP)

reproduce: $(STAMP)
	$(BIN)/anchorcov reproduce --out results

test: $(STAMP)
	$(BIN)/ruff check src tests
	$(BIN)/python -m pytest -q -n auto --dist loadgroup

warm: $(STAMP)
	$(BIN)/anchorcov warm

lint: $(STAMP)
	$(BIN)/ruff check src tests

clean:
	rm -rf $(VENV) results
