# fslab: two commands on a fresh machine
#   make demo   render the default scene (installs everything that is missing)
#   make test   run the test suite (same set-up)
PYTHON ?= python3
# pytest-xdist workers of the test targets: each test module runs on one worker, so its
# module-scoped fixtures are built once (--dist loadfile), the modules in the order
# tests/conftest.py gives them (longest first); TEST_JOBS=0 runs in one process
TEST_JOBS ?= 2
XDIST   = -n $(TEST_JOBS) --dist loadfile --no-loadscope-reorder
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.fslab-installed

.PHONY: demo test test-all lint typecheck bench-render clean setup

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/ensure-llvm.sh
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[dev]"
	@bash scripts/ensure-llvm.sh $(BIN)/python
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/fslab demo

test: $(STAMP)
	$(BIN)/python -m pytest -m "not slow and not gpu" -q $(XDIST)

test-all: $(STAMP)
	$(BIN)/python -m pytest -q $(XDIST)

lint: $(STAMP)
	$(BIN)/ruff check fslab render reconstruct benchmarks scenes scripts tests
	@$(BIN)/python scripts/link_tree.py >/dev/null
	$(BIN)/mypy
	$(BIN)/mypy benchmarks/scripts scripts

bench-render: $(STAMP)
	$(BIN)/python benchmarks/scripts/bench_render.py

clean:
	rm -rf demo-out build .pytest_cache .mypy_cache .ruff_cache
