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
fmu: $(STAMP)
	$(VENV)/bin/cosim build-fmu

demo: fmu
	$(VENV)/bin/cosim run scenarios/demo.toml --mode realtime --report

lint: $(STAMP)
	$(VENV)/bin/ruff check cosim controllers tests benchmarks
	$(VENV)/bin/mypy
	$(VENV)/bin/lint-imports --no-cache   # import-linter contracts in pyproject.toml: imports point one way

# The report's browser test (tests/test_report_browser.py) drives Debian's chromium over the DevTools protocol.
browser:
	@command -v chromium >/dev/null || { [ "$$(id -u)" = 0 ] || { echo "error: chromium missing (apt-get install -y chromium, as root)"; exit 2; }; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; }

test: fmu lint browser
	$(VENV)/bin/pytest

# The thesis's comparison (DESIGN.md §4, issue #5 deliverable 3): collect data with the nominal NMPC, train the
# GP twice — the thesis's "minimized" ([p, u] -> Δp) and "extended" ([p, γ, u] -> [Δp, Δγ]) feature sets —, fly
# the thesis case under the nominal NMPC, GP-minimized, GP-extended and DO-NMPC, and write one report with
# tables A.3/A.4, 6.1/6.2, fig. 6.1 (runs/thesis/report/report.md).
THESIS_RUNS := runs/thesis
thesis: fmu
	rm -rf $(THESIS_RUNS)
	$(VENV)/bin/cosim run scenarios/thesis_collect.toml --out $(THESIS_RUNS) --run-id collect
	$(VENV)/bin/cosim train-gp $(THESIS_RUNS)/collect -o build/gp/thesis_minimized.safetensors --feature-set minimized --stride 100 --min-lengthscale 0.3 --hyper-spacing 0 --iters 150
	$(VENV)/bin/cosim train-gp $(THESIS_RUNS)/collect -o build/gp/thesis_extended.safetensors --feature-set extended --stride 100 --min-lengthscale 0.3 --hyper-spacing 0 --iters 150
	$(PY) -m controllers.gp_nmpc --prebuild build/gp/thesis_minimized.safetensors build/gp/thesis_extended.safetensors
	$(VENV)/bin/cosim run scenarios/thesis_nmpc.toml --out $(THESIS_RUNS) --run-id nmpc
	$(VENV)/bin/cosim run scenarios/thesis_gp_minimized.toml --out $(THESIS_RUNS) --run-id gp_minimized
	$(VENV)/bin/cosim run scenarios/thesis_gp_extended.toml --out $(THESIS_RUNS) --run-id gp_extended
	$(VENV)/bin/cosim run scenarios/thesis_do_nmpc.toml --out $(THESIS_RUNS) --run-id do_nmpc
	$(VENV)/bin/cosim report $(THESIS_RUNS)/nmpc $(THESIS_RUNS)/gp_minimized $(THESIS_RUNS)/gp_extended \
		$(THESIS_RUNS)/do_nmpc --out $(THESIS_RUNS)/report

# Past the thesis's limits (issue #5 deliverable 4): erratic proximity disturbances, moving references, the GP's
# variance, the extended model at full rate — collection, training, evaluation runs and a summary table
# (runs/beyond/summary.md, benchmarks/results/gp_beyond.json).
beyond: fmu
	$(PY) -m benchmarks.gp_beyond

bench: fmu
	$(PY) -m benchmarks.run

clean:
	rm -rf fmus/build runs benchmarks/results .pytest_cache .mypy_cache .ruff_cache
