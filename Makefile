# objectworld — set-up, demo, tests and benchmarks.
# `make demo` and `make test` work on a fresh Debian/Ubuntu machine with Python 3.11.

PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
SUDO   := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: all install sysdeps demo test test-fast lint fuzz bench bench-ingest bench-discovery \
	bench-generated bench-real bench-scale bench-recluster bench-stream bench-ui ui-screenshots \
	up clean

all: install

# open3d 0.20 links against libusb-1.0 (ImportError: libusb-1.0.so.0 otherwise).
# chromium + chromium-driver run the operator page's browser tests; without them (no apt,
# another OS) those tests are skipped and `make test` says so in its summary.
sysdeps:
	@if ! /sbin/ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
		echo "installing Debian package libusb-1.0-0 (needed by open3d)"; \
		$(SUDO) apt-get update -q && $(SUDO) apt-get install -y -q libusb-1.0-0; \
	fi
	@if ! command -v chromedriver >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1; then \
		echo "installing Debian packages chromium chromium-driver (the operator page tests)"; \
		$(SUDO) apt-get install -y -q chromium chromium-driver >/dev/null 2>&1 || \
		{ $(SUDO) apt-get update -q >/dev/null && \
		  $(SUDO) apt-get install -y -q chromium chromium-driver >/dev/null; } || \
		echo "chromium not installed: the browser tests will be skipped"; \
	fi

$(STAMP): pyproject.toml | sysdeps
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	@touch $@

install: sysdeps $(STAMP)

demo: install
	$(BIN)/objectworld demo

test: install
	$(BIN)/python -m pytest -q -ra $(PYTEST_ARGS)

test-fast: install
	$(BIN)/python -m pytest -q -m "not slow" $(PYTEST_ARGS)

lint: install
	$(BIN)/ruff check .
	$(BIN)/mypy

fuzz: install
	$(BIN)/pip install -q -e '.[fuzz]'
	$(BIN)/python -m bench.fuzz_api

bench-ingest: install
	$(BIN)/python -m bench.ingest $(BENCH_ARGS)

# DATA points at the shared real data (a user's clone has only tests/data excerpts)
DATA    ?= ../shared/data
MOSD    ?= $(DATA)/mosd-learn $(DATA)/mosd-test-even
KITCHEN ?= $(DATA)/kitchen

# the core the one-core office runs pin their worker to (the rest of the service: the others)
WORKER_CORE ?= $(shell $(PYTHON) -c "import os; print(max(os.sched_getaffinity(0)))")

bench-discovery: install
	$(BIN)/objectworld bench discovery tiny
	$(BIN)/objectworld bench discovery office --workers 1 --worker-jobs 1 --worker-cores $(WORKER_CORE)
	$(BIN)/objectworld bench discovery office --workers 1 --worker-jobs 3 --worker-cores $(WORKER_CORE)
	$(BIN)/objectworld bench discovery clutter

# five worlds drawn at random (sim generate), seeds not used for tuning
SEED ?= 200
bench-generated: install
	$(BIN)/objectworld bench discovery --generated 5 --seed $(SEED)

bench-real: install
	$(BIN)/objectworld bench segmentation mosd $(MOSD) --baseline
	$(BIN)/objectworld bench kitchen $(KITCHEN)

bench-scale: install
	$(BIN)/python -m bench.scale $(BENCH_ARGS)

# a robot streaming at camera rate (keyframes, lag, disk growth)
bench-stream: install
	$(BIN)/python -m bench.stream office --fps 30 --seconds 120 $(BENCH_ARGS)

# the operator page's views at 100,000 segments (server answer per view)
bench-ui: install
	$(BIN)/python -m bench.ui_views $(BENCH_ARGS)

# the screenshots in docs/ui/ (the browser test, writing its screenshots there)
ui-screenshots: install
	OBJECTWORLD_UI_SCREENSHOTS=docs/ui $(BIN)/python -m pytest -q tests/e2e/test_ui_browser.py

bench-recluster: install
	$(BIN)/python -m bench.dp_speed
	$(BIN)/objectworld bench recluster office

bench: bench-ingest bench-discovery bench-generated bench-real bench-scale bench-recluster bench-stream bench-ui

up: install
	$(BIN)/objectworld up

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache
