# Quickstart: `make demo`, then `make test`. Both build .venv from nothing (Python >= 3.10, pip, gcc).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl

.PHONY: demo test test-all test-pins test-unpinned test-clients lint bench constraints clean

# constraints.txt pins the versions the tests were last verified with (`make constraints` writes it anew);
# pyproject.toml keeps the ranges, and a plain `pip install -e ".[dev]"` passes the tests too.
$(BIN)/segarm: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -c constraints.txt torch==2.13.0
	$(BIN)/pip install --quiet -c constraints.txt -e ".[dev]"
	touch $@

demo: $(BIN)/segarm
	$(BIN)/segarm demo --num-segments 4 --episodes 5 --num-obstacles 1 --gif demo.gif

# make test: everything but the slow tests, then the numeric pins again on torch's portable kernels (the path
# another CPU may take); make test-all: every test.
test: $(BIN)/segarm
	$(BIN)/python -m pytest -n 2 -q -m "not slow"
	$(MAKE) test-pins

test-pins: $(BIN)/segarm
	ATEN_CPU_CAPABILITY=default $(BIN)/python -m pytest -n 2 -q -p no:cacheprovider -m pins

test-all: $(BIN)/segarm
	$(BIN)/python -m pytest -n 2 -q

# the README's plain install (no constraints.txt: whatever pyproject.toml's ranges resolve to today) passes too
.venv-unpinned/.installed: pyproject.toml
	$(PYTHON) -m venv .venv-unpinned
	.venv-unpinned/bin/pip install --quiet --upgrade pip
	.venv-unpinned/bin/pip install --quiet torch==2.13.0
	.venv-unpinned/bin/pip install --quiet -e ".[dev]"
	touch $@

test-unpinned: .venv-unpinned/.installed
	.venv-unpinned/bin/python -m pytest -n 2 -q -p no:cacheprovider -m "not slow"

constraints: $(BIN)/segarm
	{ sed -n '1,/^# ---/p' constraints.txt; $(BIN)/pip freeze --exclude-editable | sed 's/+cpu$$//'; } > constraints.new
	mv constraints.new constraints.txt

# Client libraries (examples/clients, tests/clients): one venv per extra of pyproject.toml, since their pins
# conflict (ray[rllib] pins gymnasium, BenchMARL needs an older torchrl/tensordict than plain TorchRL).
CLIENTS := sb3 torchrl benchmarl rllib

.venv-%/.installed: pyproject.toml
	$(PYTHON) -m venv .venv-$*
	.venv-$*/bin/pip install --quiet --upgrade pip
	.venv-$*/bin/pip install --quiet torch==2.13.0
	.venv-$*/bin/pip install --quiet -e ".[$*]" torch==2.13.0  # (pinned again: torchvision would pull a newer torch)
	touch $@

# Each client's tests run in its own venv; tests/clients/conftest.py collects only test_<SEGARM_CLIENT>_*.py
# (and nothing at all under plain `make test`).
test-clients: $(CLIENTS:%=.venv-%/.installed)
	@failed=""; for c in $(CLIENTS); do \
	  echo "== client $$c"; \
	  SEGARM_CLIENT=$$c .venv-$$c/bin/python -m pytest -q -p no:cacheprovider tests/clients || failed="$$failed $$c"; \
	done; \
	if [ -n "$$failed" ]; then echo "client tests failed:$$failed"; exit 1; fi

lint: $(BIN)/segarm
	$(BIN)/ruff check .

bench: $(BIN)/segarm
	$(BIN)/python benchmarks/run.py env_step

clean:
	rm -rf $(VENV) .venv-unpinned $(CLIENTS:%=.venv-%) demo.gif
