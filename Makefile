# The two commands of the README:  `make run`  (quick paper workflow)  and  `make test`.
# Both create .venv and install the pinned dependencies when they are missing.
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
OUT    ?= results/paper-quick
export NUMBA_CACHE_DIR ?= $(CURDIR)/.cache/numba

.PHONY: run run-full test test-slow test-all bench lint clean-venv

$(STAMP): pyproject.toml
	@bash tools/check_system.sh
	@test -x $(PY) || "$$(bash tools/find_python.sh)" -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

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
