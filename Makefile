# The README's two commands: `make train` and `make test`. Each makes the virtual environment
# on first use. TORCH picks the torch wheel (these machines carry a CPU build of 2.13.0).
PYTHON ?= python3
VENV ?= .venv
TORCH ?= torch==2.13.0
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv test test-fast lint train benchmark clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet "$(TORCH)"
	$(BIN)/pip install --quiet -e ".[dev,benchmark]"
	touch $(STAMP)

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/pytest

# The fast tier: lint and every test not marked slow (a few minutes); `make test` runs all.
test-fast: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/pytest -m "not slow"

lint: $(STAMP)
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

RUN := runs/planar-cnn-gn-table1-seed0

# Ctrl-C checkpoints (after the current update) and exits; `make train` again continues.
# The updates use the cores other processes leave idle, measured before each one (every core
# on a machine of its own, one beside another training: update_threads=none; BENCHMARKS.md).
train: $(STAMP)
	@if [ -f $(RUN)/config.json ]; then \
		GRAPHREACH_RESUME_HINT="make train" $(BIN)/python -m training.train --resume $(RUN); \
	else \
		GRAPHREACH_RESUME_HINT="make train" $(BIN)/python -m training.train --env planar --model cnn-gn --steps 1000000 --seed 0 --set update_threads=none --out runs; \
	fi
	@echo "results in $(RUN): eval.csv, tb/ (tensorboard --logdir $(RUN)/tb), best_model.zip"

benchmark: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python benchmarks/env_throughput.py
	$(BIN)/python benchmarks/train_throughput.py

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
