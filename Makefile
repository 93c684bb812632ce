# radet developer commands. Every target installs what it needs on first use into .venv.
# On the CPU-only build machines torch is pinned to the CPU wheel that lies on disk
# (a plain `torch` would pull a multi-GB CUDA build); pyproject.toml keeps a range.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
TORCH_PIN ?= torch==2.13.0
STAMP  := $(VENV)/.radet-installed

.PHONY: install test test-all train lint format data bench reference reference-report clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet "$(TORCH_PIN)"
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	# the native sparse-conv op (C++, ~30 s; radet/modules/native.py): built now, not at the first test
	$(BIN)/python -m radet.modules.native
	touch $(STAMP)

install: $(STAMP)

# The README's test command: the fast suite (slow tests excluded), < 10 min on 2 cores. Two pytest-xdist
# workers of one torch thread each, a test file per worker (module fixtures are built once): 3 min 59 s
# against 7 min 15 s in one process on this project's 2-core CPU (2026-12-17). TEST_WORKERS=0: one process.
TEST_WORKERS ?= 2
PYTEST := OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile
test: $(STAMP)
	$(PYTEST)

# Everything, including tests marked `slow`.
test-all: $(STAMP)
	$(PYTEST) -m "slow or not slow"

train: $(STAMP)
	$(BIN)/python -m radet.train model=skpp_dpvcn $(ARGS)

# The reference results on the embedded set (docs/training.md "Reference results"): every variant x 3 seeds,
# ~2 h on 2 cores; rerun to finish an interrupted sweep. Then the tables, CSVs and plots in docs/results.
REFERENCE_SWEEP ?= logs/reference_embedded/sweep
reference: $(STAMP)
	$(BIN)/python -m radet.train -m experiment=reference_embedded $(ARGS)
	$(MAKE) reference-report

reference-report: $(STAMP)
	for t in 1 2; do \
	  $(BIN)/python -m radet.report $(REFERENCE_SWEEP) --table $$t --only-table --strict \
	    --out docs/results/embedded_table$$t.md --plot docs/results/embedded_table$$t.png && \
	  $(BIN)/python -m radet.report $(REFERENCE_SWEEP) --table $$t --only-table --strict \
	    --format csv --out docs/results/embedded_table$$t.csv || exit 1; \
	done

# Write the embedded synthetic nuScenes-format dataset (the default `data=` choice).
data: $(STAMP)
	$(BIN)/python -m radet.data.synthetic --out data/synthetic $(ARGS)

bench: $(STAMP)
	$(BIN)/python -m radet.bench $(ARGS)

lint: $(STAMP)
	$(BIN)/ruff check src tests
	$(BIN)/ruff format --check src tests
	$(BIN)/lint-imports

format: $(STAMP)
	$(BIN)/ruff format src tests
	$(BIN)/ruff check --fix src tests

clean:
	rm -rf $(VENV) build dist src/*.egg-info .pytest_cache .ruff_cache logs outputs multirun
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
