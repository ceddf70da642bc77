# Every target creates .venv itself when it is missing (only python3 is needed).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
REPORT ?= comparisons/reports/latest
JOBS ?= 2
# Physics in the loop (docs/physics.md); the Panda scenarios run it at dt = 1 ms, the
# arm's real period. `make report PHYSICS=` skips it (kinematic runs only, faster).
PHYSICS ?= --physics
# The benchmark's size in the report targets (the defaults, 200 states x 10 rounds, take
# minutes on 2 busy cores); it also runs 2 s of classic and bfr-qp closed loop on every
# scenario (--closed-loop 0 skips that). docs/comparison.md, "Benchmark".
BENCH_ARGS ?= --states 40 --rounds 3

.PHONY: setup lock property-search report reference check test lint typecheck format bench \
	docs examples wheel-smoke clean

setup: $(STAMP)

# Installs the exact versions of constraints.txt (the lock); `make lock` regenerates it.
$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade -c constraints.txt pip
	$(PY) -m pip install --quiet -c constraints.txt -e ".[test,dev,docs]"
	$(PY) -m bfr_qp.harness.warm
	touch $(STAMP)

## Regenerate constraints.txt from the newest releases allowed by pyproject.toml, then test.
lock:
	rm -rf .venv-lock
	$(PYTHON) -m venv .venv-lock
	.venv-lock/bin/python -m pip install --quiet --upgrade pip
	.venv-lock/bin/python -m pip install --quiet ".[test,dev,docs]"
	{ sed -n '1,3p' constraints.txt; .venv-lock/bin/python -m pip freeze --all \
	  | grep -v -e '^bfr_qp' -e '^bfr-qp' -e '^setuptools==' -e '^-e' -e '^#'; } > constraints.new
	mv constraints.new constraints.txt
	rm -rf .venv-lock
	$(MAKE) test

## A deeper property search than CI's (5,000 examples per property; takes minutes).
property-search: $(STAMP)
	BFR_PROPERTY_EXAMPLES=$${BFR_PROPERTY_EXAMPLES:-5000} $(VENV)/bin/python -m pytest -q \
	  -p no:cacheprovider tests/test_properties.py

## The main job: every method on every scenario, report in $(REPORT)/.
report: $(STAMP)
	$(VENV)/bin/bfr-qp compare --output $(REPORT) --jobs $(JOBS) $(PHYSICS)
	$(VENV)/bin/bfr-qp benchmark --output $(REPORT) $(BENCH_ARGS)

## Regenerate the committed reference report.
reference: $(STAMP)
	$(VENV)/bin/bfr-qp compare --output comparisons/reports/reference --jobs $(JOBS) --physics --no-video
	$(VENV)/bin/bfr-qp benchmark --output comparisons/reports/reference $(BENCH_ARGS)

## Everything CI checks, in order: lint, format, types, tests, docs, examples, the wheel.
check: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy
	$(VENV)/bin/python -m pytest -q
	$(MAKE) docs
	$(MAKE) examples
	$(MAKE) wheel-smoke

## Lint and format check, then the test suite.
test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/python -m pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

typecheck: $(STAMP)
	$(VENV)/bin/mypy

## HTML docs from docs/*.md and the docstrings, offline, warnings are errors -> docs/_build/html.
docs: $(STAMP)
	rm -rf docs/_build docs/api/generated docs/_generated
	$(VENV)/bin/sphinx-build -W --keep-going -q -b html docs docs/_build/html

## Build the wheel, install it into a fresh venv, run bfr-qp compare from a temporary folder.
wheel-smoke: $(STAMP)
	$(PY) tools/wheel_smoke.py

format: $(STAMP)
	$(VENV)/bin/ruff check --fix .
	$(VENV)/bin/ruff format .

## Per-step timing against plain mink: medians, ratios and issue 11's targets (met / not met).
bench: $(STAMP)
	$(VENV)/bin/bfr-qp benchmark --output $(REPORT) $(BENCH_ARGS)

examples: $(STAMP)
	for f in examples/*.py; do echo "== $$f"; $(PY) $$f || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache .mypy_cache docs/_build docs/api/generated docs/_generated
