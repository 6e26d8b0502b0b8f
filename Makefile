# Two commands do all set-up on a machine that has only Python 3.11 and pip:
#   make reproduce   runs the main job (creates .venv on first use)
#   make test        runs the whole test suite (creates .venv on first use)
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: reproduce test lint warm clean

# The packages are installed by uv where pip can install it (uv fetches and unpacks them in
# parallel: 4 s against pip's 44 s on the 2-core machine), else by pip. uv does not read pip's
# configuration (its indexes, constraints): where uv cannot install from its index, pip does.
# The venv is made without pip (ensurepip takes 6 s) and the invoking pip puts uv in it
# (`pip --python`, pip >= 22.3); uv then installs pip too, for the commands the README gives.
# Where that fails, ensurepip and pip do everything, as before.
# Bytecode: no import writes it where PYTHONDONTWRITEBYTECODE is set, and every process (the
# tests start some 200) would compile its imports again; compileall writes it in parallel,
# leaving out the packages' own test suites, which nothing imports (7 s against uv's
# --compile-bytecode 14 s). Then the kernels are compiled ahead (`anchorcov warm`), so that the
# first `make reproduce` or `make test` finds the kernel cache warm. warm leaves a core idle
# for a while (its workers wait for the kernels they share): the packages its workers import
# (WARM_IMPORTS, those of a warm workload's process) are compiled first, the rest of the venv
# beside warm at the lowest priority (on 2 cores 43-49 s against 55-61 s one after the other).
# Bytecode and kernels are only optimisations: if a step fails, the commands compile what they
# need themselves (and the tests say what is wrong).
SITE = $(VENV)/lib/python3*/site-packages
WARM_IMPORTS = numpy numba llvmlite scipy pydantic pydantic_core annotated_types \
  typing_inspection typing_extensions.py yaml
$(STAMP): pyproject.toml
	$(PYTHON) -m venv --without-pip $(VENV)
	$(PYTHON) -m pip --python $(BIN)/python install --quiet uv 2>/dev/null || true
	if [ -x $(BIN)/uv ] && $(BIN)/uv pip install --quiet --python $(BIN)/python \
	    -e '.[test]' pip; then :; else \
	  $(BIN)/python -m ensurepip --upgrade --default-pip >/dev/null && \
	  $(BIN)/python -m pip install --quiet --upgrade pip && \
	  $(BIN)/python -m pip install --quiet -e '.[test]'; fi
	-$(BIN)/python -m compileall -qq -j 0 -x '/tests?/' src $(addprefix $(SITE)/,$(WARM_IMPORTS))
	-nice -n 19 $(BIN)/python -m compileall -qq -j 0 -x '/tests?/' $(VENV)/lib & \
	  $(BIN)/anchorcov warm --quiet; wait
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
