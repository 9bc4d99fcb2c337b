# One command each: every target creates the virtual environment when missing,
# installs the pinned packages, builds what it needs and runs.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
FMU    := dist/FlexibleFiveBar.fmu
JOBS   ?= 2
# The build uses mingw-w64 for the win64 binary when it is on PATH (FFB_NO_WIN64=1 skips it,
# FFB_REQUIRE_WIN64=1 makes its absence an error). In CI (CI=true) it is required, and the
# tests fail instead of skipping where a toolchain is missing (.ci/run installs them).
ifeq ($(CI),true)
export FFB_REQUIRE_WIN64 ?= 1
endif

.PHONY: demo test test-fast bench fmu pymodel qpkernel modelica lint clean venv

venv: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade "pip==26.3"
	$(PY) -m pip install --quiet -c constraints.txt -e ".[dev]"
	@touch $(STAMP)

fmu: $(STAMP)
	$(PY) -m fmu_build

# The model functions compiled for fast numeric Python (reference solutions in the tests);
# built once here so parallel test workers do not race to build it.
pymodel: $(STAMP) qpkernel
	$(PY) -c "from fmu_build.model.compiled import library; print('[pymodel]', library())"

# The MPC's constrained step in C (pycontroller/native/qp_kernel.c), built with the detected
# compiler; without it the controller uses the numpy implementation of the same method.
qpkernel: $(STAMP)
	$(PY) -c "from pycontroller.qp_kernel import build; print('[qp kernel]', build())"

demo: $(STAMP) fmu qpkernel
	$(PY) -m cosim demo --out results

test: $(STAMP) fmu pymodel
	$(PY) -m ruff check .
	$(PY) -m pytest -n $(JOBS) -q tests

# The fast subset (docs/testing.md): everything but the slow, Dask, wine and sanitizer tests.
FAST := not slow and not cluster and not win64 and not sanitizer
test-fast: $(STAMP) fmu pymodel
	$(PY) -m ruff check .
	$(PY) -m pytest -n $(JOBS) -q -m "$(FAST)" tests

bench: $(STAMP) fmu qpkernel
	$(PY) -m cosim.bench

# Regenerate the committed Modelica model after a change of the model definition
# (tests/test_modelica.py fails while the committed copy is stale).
modelica: $(STAMP)
	$(PY) -m fmu_build.generate.modelica --out modelica/FlexibleFiveBar.mo

# Mutation test (not part of `make test`; 11-23 min on the shared 2 cores, docs/testing.md):
# each named edit of tests/mutation/mutants.toml in a scratch copy, rebuilt and tested.
# `make mutate MUTATE_ARGS=--check` only verifies that every edit still applies.
.PHONY: mutate
MUTATE_ARGS ?=
mutate: $(STAMP)
	$(PY) tests/mutation/run.py $(MUTATE_ARGS)

lint: $(STAMP)
	$(PY) -m ruff check .

clean:
	rm -rf build dist results .pytest_cache
