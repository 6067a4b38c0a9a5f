# Set-up and entry points. Each target creates the environment and installs on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: train test test-all

$(BIN)/.installed: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# torch first, pinned: 2.13.0 is the CPU build on this machine's disk; an unpinned
	# resolve could pull a multi-GB CUDA build.
	$(BIN)/pip install --quiet torch==2.13.0
	# constraints.txt: the package versions the results were measured with (a change of
	# packages may be why seeded runs differed between sessions; docs/RESULTS.md).
	$(BIN)/pip install --quiet -c constraints.txt -e ".[test]"
	touch $@

# The default run shows HAS learning within minutes: hindsight relabelling of the high level on
# FetchReach (HAS without relabelling learns it too, but needs 16-26k steps, about 10 minutes
# here; docs/RESULTS.md). ARGS come after these, so any of them can be overridden
# (e.g. ARGS="variant=has collector.total_frames=30000").
TRAIN_DEFAULTS ?= variant=has_her collector.total_frames=10000

train: $(BIN)/.installed
	MUJOCO_GL=egl $(BIN)/python recipes/train.py $(TRAIN_DEFAULTS) $(ARGS)

test: $(BIN)/.installed
	MUJOCO_GL=egl OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q $(ARGS)

test-all: $(BIN)/.installed
	MUJOCO_GL=egl OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q -m "slow or not slow" $(ARGS)
