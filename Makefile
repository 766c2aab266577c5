# The two commands of the README:  `make run`  (quick paper workflow)  and  `make test`.
# Both first run the set-up when it is missing: create .venv, install the pinned
# dependencies, and compile the Numba kernels once (tools/compile_kernels.py), so that no
# run pays the compilation. The kernel cache lives in NUMBA_CACHE_DIR; common/numba_cache.py
# drops it when a source changes, with or without this variable.
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
OUT    ?= results/paper-quick
export NUMBA_CACHE_DIR ?= $(CURDIR)/.cache/numba

.PHONY: run run-full test test-slow test-all bench lint compile clean-venv

$(STAMP): pyproject.toml
	@bash tools/check_system.sh
	@test -x $(PY) || "$$(bash tools/find_python.sh)" -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	$(PY) tools/compile_kernels.py
	@touch $(STAMP)

compile: $(STAMP)
	$(PY) tools/compile_kernels.py

run: $(STAMP)
	$(PY) -m workflows run paper --quick --out $(OUT)

run-full: $(STAMP)
	$(PY) -m workflows run paper --out results/paper-full

test: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

test-all: $(STAMP)
	$(PY) -m pytest -q

BENCHES := dem_hertz_accuracy dem_scaling dem_peers dem_lammps homog_scaling fem_return_map fem_hole_scf \
           fem_newton_cost fem_biaxial workflows_band_detector
bench: $(STAMP)
	@for b in $(BENCHES); do echo "== $$b"; $(PY) benchmarks/$$b.py || exit 1; done

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean-venv:
	rm -rf $(VENV)
