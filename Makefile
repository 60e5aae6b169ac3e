# bonegraph — make demo | make test | make bench. Each target sets up .venv first.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# three.js for report.html's 3D viewer, pinned by package-lock.json (npm ci writes this file)
JS     := node_modules/.package-lock.json

.PHONY: demo test bench matrix setup clients lint

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[test,bench]"
	@touch $(STAMP)

$(JS): package-lock.json
	@if command -v npm >/dev/null 2>&1; then npm ci --no-audit --no-fund --loglevel=error || \
	  echo "npm ci failed: report.html is written without its 3D viewer (make setup retries)"; \
	  else echo "npm not found: report.html is written without its 3D viewer (install Node.js and npm, then make setup)"; fi

setup: $(STAMP) $(JS)

# The real programs the tests drive, as Debian packages named like their commands: headless Chromium
# (the report in a browser) and PrusaSlicer (it reads and slices the print files). Installed with
# apt-get when root; else the tests that need a missing one skip and say so.
CLIENTS := chromium prusa-slicer
clients:
	@missing=$$(for c in $(CLIENTS); do command -v $$c >/dev/null 2>&1 || printf '%s ' $$c; done); \
	[ -z "$$missing" ] || { [ "$$(id -u)" = 0 ] && apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; } || \
	  echo "$${missing}not installed (as root: apt-get install $${missing% }): the tests that drive them skip"

demo: $(STAMP) $(JS)
	$(VENV)/bin/bonegraph run graphs/demo.json --out out/demo

test: $(STAMP) $(JS) clients
	$(VENV)/bin/pytest -q

bench: $(STAMP) $(JS)
	@mkdir -p bench/results
	@for script in bench/bench_*.py; do echo "== $$script"; $(PY) $$script || exit 1; done

# Every shipped print graph on every real case in ../shared/data (~45 min on 2 cores).
matrix: $(STAMP)
	$(PY) bench/real_matrix.py

lint: $(STAMP)
	$(VENV)/bin/ruff check src nodes tests bench
