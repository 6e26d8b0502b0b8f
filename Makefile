# Two commands do all set-up on a machine that has only Python 3.11 and pip:
#   make reproduce   runs the main job (creates .venv on first use)
#   make test        runs the whole test suite (creates .venv on first use)
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: reproduce test lint warm clean

# The packages are installed by uv where pip can install it (uv fetches and unpacks them in
# parallel: 18 s against pip's 44 s on the 2-core machine), else by pip. uv does not read pip's
# configuration (its indexes, constraints): where uv cannot install from its index, pip does.
# anchorcov's own sources are byte-compiled after installing: no import writes them where
# PYTHONDONTWRITEBYTECODE is set, and every process (the tests start some 150) would compile
# them again. Then the kernels are compiled ahead (`anchorcov warm`), so that the first
# `make reproduce` or `make test` finds the kernel cache warm. Both are only optimisations: if
# one fails, the commands compile what they need themselves (and the tests say what is wrong).
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet uv || true
	if [ -x $(BIN)/uv ] && $(BIN)/uv pip install --quiet --python $(BIN)/python \
	    --compile-bytecode -e '.[test]'; then :; else \
	  $(BIN)/python -m pip install --quiet --upgrade pip && \
	  $(BIN)/python -m pip install --quiet -e '.[test]'; fi
	-$(BIN)/python -m compileall -qq src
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
