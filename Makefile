# Two commands for a newcomer on a fresh machine:
#   make demo   set up the venv and run the main job (train the default block policy,
#               certify it, measure it on fresh starts, plot and film it)
#   make test   set up the venv and run the test suite
VENV ?= .venv
PY := $(VENV)/bin/python
PYTHON ?= python3
OUT ?= out/demo

.PHONY: setup demo test bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# Pinned first: an unpinned torch would pull a multi-GB CUDA build.
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[test]'
	touch $@

setup: $(VENV)/.installed

demo: setup
	MPLBACKEND=Agg $(PY) examples/demo.py --out $(OUT)

test: setup
	MPLBACKEND=Agg $(PY) -m pytest

bench: setup
	$(PY) benchmarks/bench_policy.py
	$(PY) benchmarks/bench_certify.py
	$(PY) benchmarks/bench_controller.py
	$(PY) benchmarks/bench_cem.py --full-block
	$(PY) benchmarks/bench_geodesic.py
	$(PY) benchmarks/bench_egm.py --seconds 60

clean:
	rm -rf $(VENV) out .pytest_cache .hypothesis
