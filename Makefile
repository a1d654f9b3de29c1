# luojia-map developer commands. `make setup` once, then `make demo` / `make test`.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: setup demo test test-all lint bench clean

$(BIN)/luojia: pyproject.toml setup.py $(wildcard luojia_map/csrc/*.cpp luojia_map/csrc/*.hpp)
	@# open3d's wheel links libusb and libgomp at import time; install them when missing.
	@if ! ldconfig -p 2>/dev/null | grep -q libusb-1.0.so.0 || ! ldconfig -p 2>/dev/null | grep -q libgomp.so.1; then \
		if [ "$$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq libusb-1.0-0 libgomp1 >/dev/null; \
		else echo "open3d needs libusb-1.0-0 and libgomp1: sudo apt-get install libusb-1.0-0 libgomp1"; fi; \
	fi
	@# the compiled cores (setup.py) need a C++17 compiler
	@if ! command -v g++ >/dev/null 2>&1; then \
		if [ "$$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq g++ >/dev/null; \
		else echo "the compiled core needs g++: sudo apt-get install g++"; fi; \
	fi
	@# the browser tests open report.html in Debian's headless chromium (no browser download)
	@if ! command -v chromium >/dev/null 2>&1; then \
		if [ "$$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq chromium >/dev/null; \
		else echo "the browser tests need chromium: sudo apt-get install chromium"; fi; \
	fi
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[dev]"
	@touch $(BIN)/luojia

setup: $(BIN)/luojia

demo: setup
	$(BIN)/luojia demo --out demo-out --force

test: setup
	$(BIN)/python -m pytest

test-all: setup
	$(BIN)/python -m pytest -m ""

lint: setup
	$(BIN)/ruff check luojia_map cli tests benchmarks
	$(BIN)/ruff format --check luojia_map cli tests benchmarks
	$(BIN)/clang-format --dry-run --Werror luojia_map/csrc/*.cpp luojia_map/csrc/*.hpp
	@# mypy finds the CLI (./cli) by its installed name through this link (see pyproject)
	@mkdir -p build/mypy && ln -sfn ../../cli build/mypy/luojia_cli
	$(BIN)/mypy

bench: setup
	$(BIN)/python benchmarks/run_all.py

clean:
	rm -rf $(VENV) demo-out .pytest_cache .ruff_cache .mypy_cache build/mypy
