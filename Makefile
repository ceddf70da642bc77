# Every target creates .venv itself when it is missing (only python3 is needed).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
REPORT ?= comparisons/reports/latest
JOBS ?= 2

.PHONY: setup report reference test lint format bench examples clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test]"
	touch $(STAMP)

## The main job: every method on every scenario, report in $(REPORT)/.
report: $(STAMP)
	$(VENV)/bin/bfr-qp compare --output $(REPORT) --jobs $(JOBS)
	$(VENV)/bin/bfr-qp benchmark --output $(REPORT)

## Regenerate the committed reference report.
reference: $(STAMP)
	$(VENV)/bin/bfr-qp compare --output comparisons/reports/reference --jobs $(JOBS)
	$(VENV)/bin/bfr-qp benchmark --output comparisons/reports/reference

## Lint, then the test suite.
test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/python -m pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: $(STAMP)
	$(VENV)/bin/ruff check --fix .
	$(VENV)/bin/ruff format .

## Per-step timing against plain mink (medians and ratios).
bench: $(STAMP)
	$(VENV)/bin/bfr-qp benchmark --output $(REPORT)

examples: $(STAMP)
	for f in examples/*.py; do echo "== $$f"; $(PY) $$f || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache
