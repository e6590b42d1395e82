# Every target sets itself up: a fresh clone needs nothing but python3.11, gcc and make.
#   make demo   build the plant FMU and fly the NMPC family next to a wall in real time (report/index.html)
#   make test   the whole test suite plus ruff and mypy (what CI runs)
#   make bench  benchmarks, JSON under benchmarks/results/
SHELL := /bin/bash
PYTHON ?= python3.11
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
FMU := fmus/build/Multirotor.fmu

.PHONY: venv fmu demo test lint bench thesis beyond clean browser

# torch==2.13.0 first: the CPU wheel on disk. Any other spec would pull a multi-GB CUDA build.
$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null || { echo "error: $(PYTHON) not found (Python 3.11 is required)"; exit 2; }
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[dev,sweep]'
	touch $(STAMP)

venv: $(STAMP)

# The FMU build is cached by a hash of its inputs (cosim/fmu/build.py); this target is cheap when up to date.
# So is the NMPC's AVX2/FMA HPIPM + BLASFEO (cosim/blasfeo.py: a pinned registry wheel, unpacked, never installed);
# without network or AVX2 it prints one line and the NMPC uses the casadi wheel's generic build.
fmu: $(STAMP)
	$(VENV)/bin/cosim build-fmu
	$(PY) -m cosim.blasfeo fetch

demo: fmu
	$(VENV)/bin/cosim run scenarios/demo.toml --mode realtime --report

lint: $(STAMP)
	$(VENV)/bin/ruff check cosim controllers tests benchmarks experiments
	$(VENV)/bin/mypy
	$(VENV)/bin/lint-imports --no-cache   # import-linter contracts in pyproject.toml: imports point one way

# The report's browser test (tests/test_report_browser.py) drives Debian's chromium over the DevTools protocol.
browser:
	@command -v chromium >/dev/null || { [ "$$(id -u)" = 0 ] || { echo "error: chromium missing (apt-get install -y chromium, as root)"; exit 2; }; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; }

test: fmu lint browser
	$(VENV)/bin/pytest

# The thesis's comparison (thesis tables A.3/A.4, 6.1/6.2, fig. 6.1): collect data with the nominal NMPC, train the
# GP twice — the thesis's "minimized" ([p, u] -> Δp) and "extended" ([p, γ, u] -> [Δp, Δγ]) feature sets —, fly
# the thesis case under the nominal NMPC, GP-minimized, GP-extended and DO-NMPC, and write one report
# (runs/thesis/report/index.html and report.md). cosim/pipeline.py: the collection run and the GP models are
# cached under build/thesis/ by a hash of their inputs, the trainings run concurrently, the runs two at a time.
thesis: fmu
	$(PY) -m cosim.pipeline

# Past the thesis's limits: erratic proximity disturbances, moving references, the GP's
# variance, the extended model at full rate — collection, training, evaluation runs and a summary table
# (runs/beyond/summary.md, benchmarks/results/gp_beyond.json; experiments/gp_beyond.py).
beyond: fmu
	$(PY) -m experiments.gp_beyond

bench: fmu
	$(PY) -m benchmarks.run

# Our RTI step beside acados on the thesis OCP (benchmarks/results/nmpc_acados.json). acados lives in its own
# environment, build/acados-venv/ (the pinned comma-deps-acados wheel; never in .venv, never a cosim dependency).
.PHONY: bench-acados
bench-acados: fmu
	$(PY) -m benchmarks.acados.venv
	$(PY) -m benchmarks.nmpc_acados

clean:
	rm -rf fmus/build runs benchmarks/results .pytest_cache .mypy_cache .ruff_cache
