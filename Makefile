# Two entry points (see README): `make run` and `make test`. Both create the virtual
# environment on first use, so each works on a fresh machine.
PYTHON ?= python3
VENV ?= .venv
# The torch build to install before the package. The default is the release this project is
# tested with; pip takes a CPU wheel where one is provided locally and the platform default
# (CUDA on Linux x86_64) elsewhere. Override e.g. `make TORCH_SPEC="torch>=2.11" test`.
TORCH_SPEC ?= torch==2.13.0
# Threads for torch in the demo and tests; oversubscribing small machines is several times slower.
export OMP_NUM_THREADS ?= 1
# pytest-xdist workers for the test targets, one torch thread each: two, CI's cores. On a larger
# machine `make test TEST_WORKERS=auto` takes one per core; `TEST_WORKERS=0` runs in one process.
TEST_WORKERS ?= 2
XDIST := $(if $(filter 0,$(TEST_WORKERS)),-p no:xdist,-n $(TEST_WORKERS) --dist worksteal)

BIN := $(VENV)/bin
STAMP := $(VENV)/.coxq-installed
DRIVING_STAMP := $(VENV)/.coxq-driving-installed

.PHONY: setup run demo test test-slow test-driving bench clean

$(STAMP): pyproject.toml Makefile
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet "$(TORCH_SPEC)"
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $@

$(DRIVING_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[test,driving]"
	touch $@

setup: $(STAMP)

# The main job: train_coxq.py on its defaults (COX-Q on SafetyHopperVelocity-v1, 1M frames).
# Pass hydra overrides with ARGS, e.g. make run ARGS="env=ToyHazard-v0 frames=20000".
run: $(STAMP)
	$(BIN)/python train_coxq.py $(ARGS)

demo: $(STAMP)
	$(BIN)/coxq-demo $(ARGS)

# Lint (ruff, then the import layers of pyproject's [tool.importlinter]), then the tests. pytest
# exits 5 when it collected no test: that is a failure here, never a silent pass.
# The tests install the optional `driving` extra too (SMARTS, SUMO, pybullet: about 0.8 GB and
# a minute or two), so that CI covers the driving tasks; `make test SKIP_DRIVING=1` leaves it
# out, and the driving tests then skip with the reason.
test: $(if $(SKIP_DRIVING),$(STAMP),$(DRIVING_STAMP))
	$(BIN)/ruff check coxq_torchrl tests benchmarks
	$(BIN)/lint-imports --no-logo
	@$(BIN)/python -m pytest $(XDIST) $(PYTEST_ARGS); rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "pytest collected no tests: failing" >&2; exit 1; fi; exit $$rc

test-slow: $(STAMP)
	$(BIN)/python -m pytest -m slow $(XDIST) $(PYTEST_ARGS)

# The SMARTS driving tests alone (they need the `driving` extra, installed here): every test
# marked `driving` under tests/ (a module opts in with `pytestmark = pytest.mark.driving`). This
# -m replaces the `-m 'not slow'` of pyproject's addopts, so driving tests marked slow run too.
test-driving: $(DRIVING_STAMP)
	$(BIN)/python -m pytest -m driving $(XDIST) $(PYTEST_ARGS)

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_toy_hazard.py

clean:
	rm -rf $(VENV) .pytest_cache
