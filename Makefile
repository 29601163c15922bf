# heightcast — `make demo` runs the viewer on http://127.0.0.1:8000, `make test` runs every test,
# `make check` the pure unit tests (pytest without gl/gdal/slow, and vitest) in well under a minute.
# Each step leaves a stamp, so a second run rebuilds nothing that is up to date.

PYTHON    ?= python3
VENV      := .venv
PY        := $(VENV)/bin/python
PYTEST    := $(VENV)/bin/pytest
# The pure unit tests: no EGL context, no GDAL referee, nothing over a few seconds (see pyproject's markers).
FAST_TESTS := not gl and not gdal and not slow
DATA      ?= data
HOST      ?= 127.0.0.1
PORT      ?= 8000
export EGL_PLATFORM      ?= surfaceless
export PYOPENGL_PLATFORM ?= egl

SYSTEM_STAMP := $(VENV)/.stamp-system
PY_STAMP     := $(VENV)/.stamp-python
NPM_STAMP    := node_modules/.stamp-npm
GECKODRIVER  := .cargo-tools/bin/geckodriver
GECKODRIVER_VERSION := 0.37.1
WEB_DIST     := web/dist/index.html
EXT_SOURCES  := CMakeLists.txt $(wildcard ingest/_geo/*.cpp ingest/_geo/*.hpp)
WEB_SOURCES  := $(shell find web/src web/shaders web/public web/index.html -type f 2>/dev/null) vite.config.ts tsconfig.json

.PHONY: demo check test test-python test-web test-browser test-firefox bench bench-scale setup build samples serve goldens clean

demo: setup build samples
	@echo "heightcast: serving on http://$(HOST):$(PORT)"
	$(VENV)/bin/heightcast serve --data $(DATA) --host $(HOST) --port $(PORT)

setup: $(PY_STAMP) $(NPM_STAMP) $(GECKODRIVER)

build: $(WEB_DIST)

# System packages: checked once per venv (dpkg-query), installed only when missing.
$(SYSTEM_STAMP): .ci/system-packages
	@.ci/system-packages
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "heightcast needs Python 3.11+, got " + sys.version'
	@mkdir -p $(VENV) && touch $@

$(VENV)/bin/python: | $(SYSTEM_STAMP)
	$(PYTHON) -m venv $(VENV)

# The Python package, editable, with the C++ extension (rebuilt when its sources change).
$(PY_STAMP): pyproject.toml $(EXT_SOURCES) $(SYSTEM_STAMP) | $(VENV)/bin/python
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q scikit-build-core nanobind
	$(PY) -m pip install -q --no-build-isolation -e ".[dev]"
	@touch $@

# WebDriver for Debian's firefox-esr, built from crates.io (the Firefox test drives it; ~3 min once).
$(GECKODRIVER): | $(SYSTEM_STAMP)
	@command -v cargo >/dev/null || { echo "the Firefox test needs cargo (rustup) to build geckodriver" >&2; exit 1; }
	cargo install geckodriver --version $(GECKODRIVER_VERSION) --locked --root .cargo-tools --quiet

$(NPM_STAMP): package.json package-lock.json
	npm ci --no-audit --no-fund
	@touch $@

$(WEB_DIST): $(NPM_STAMP) $(WEB_SOURCES)
	npx vite build --logLevel warn

samples: $(PY_STAMP)
	$(PY) -c 'import ingest.samples as s; s.write_samples("$(DATA)")'

serve: setup build
	$(VENV)/bin/heightcast serve --data $(DATA) --host $(HOST) --port $(PORT)

# The fast loop: pure unit tests (pytest -m "$(FAST_TESTS)", then vitest); no Vite build, no
# browser, no server processes. Both runners run; the target fails if either did.
check: $(PY_STAMP) $(NPM_STAMP)
	@rc=0; \
	$(PYTEST) -q -p no:cacheprovider -m "$(FAST_TESTS)" --ignore=tests/browser_firefox || rc=1; \
	npx vitest run || rc=1; \
	exit $$rc

# Every test: pytest (unit, ingest, parity, server, headless render), vitest, browser (Chromium
# through node, then Firefox through pytest + selenium). Each runner runs even if an earlier one
# failed; the target fails if any did.
test: setup build
	@rc=0; \
	$(MAKE) --no-print-directory test-python || rc=1; \
	$(MAKE) --no-print-directory test-web || rc=1; \
	$(MAKE) --no-print-directory test-browser || rc=1; \
	$(MAKE) --no-print-directory test-firefox || rc=1; \
	exit $$rc

# Every pytest test but the Firefox one: none of them needs the Vite build (the server tests write
# their own stand-in viewer). Two worker processes (pytest-xdist), each test file whole on one of
# them (--dist loadfile: a module's fixtures are built once); PYTEST_WORKERS=0 runs in-process.
PYTEST_WORKERS ?= 2
test-python: setup
	$(PYTEST) -q -n $(PYTEST_WORKERS) --dist loadfile --durations=15 --ignore=tests/browser_firefox

test-web: $(NPM_STAMP)
	npx vitest run

test-browser: setup build
	node --test --test-concurrency=1 tests/browser/

test-firefox: setup build
	$(PYTEST) -q tests/browser_firefox

bench: setup build
	@for b in bench/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

# Streaming alone (issue 13): on the 32,768^2 synthetic set at $(SYN32K) (written there first if missing, ~400 s)
# and San Francisco North; bench/results/stream.json + stream.png.
SYN32K ?= /tmp/syn32k
bench-stream: setup build
	$(PY) bench/bench_stream.py --syn32k $(SYN32K)

# Issue 14's ingest at scale (about 15 min on 2 cores; generated 10,012^2 GeoTIFFs in /tmp, 2.6 GB of
# disk): heightcast beside gdalwarp + rio rgbify on one file, peak RSS at 1/3/6 files and 1/2 workers,
# folder vs PMTiles sizes -> bench/results/ingest_scale.json/.png. Not part of `make bench` (its length).
bench-scale: setup
	nice $(PY) bench/bench_ingest.py --scale 10012

goldens: setup
	$(PY) -m tests.render.regenerate_goldens

clean:
	rm -rf $(VENV) build node_modules web/dist .cargo-tools
