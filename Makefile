# padpose: `make demo` runs the main job on a built-in default; `make test` builds and runs every test.
# Both do their own set-up: Debian packages (when root; otherwise the exact apt-get line), a venv, the build.
SHELL := /bin/bash
PYTHON ?= /usr/bin/python3
VENV := .venv
VPY := $(VENV)/bin/python
BUILD := build
JOBS ?= 2
CMAKE ?= $(shell command -v /usr/bin/cmake || command -v cmake)
APT_PACKAGES := $(shell grep -v '^\s*\#' requirements/apt.txt | xargs)

.PHONY: all deps apt venv build test selftest pytest sanitize demo bench eval wheel deb clean help

all: build

help:
	@echo "make test   - install deps, build, run the C++ selftest and pytest (what CI runs)"
	@echo "make sanitize - the core under ASan + UBSan: selftest, 60 s of fuzzing, bindings smoke test (CI too)"
	@echo "make demo   - render a simulated descent and run the whole pipeline on it"
	@echo "make bench  - speed benchmarks (corners + pose per frame, one thread)"
	@echo "make wheel  - build the Python wheel with scikit-build-core"

apt:
	@missing=$$(for p in $(APT_PACKAGES); do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q "install ok installed" || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    echo "installing Debian packages: $$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing; \
	  else \
	    echo "missing Debian packages; run:  sudo apt-get install -y $$missing"; exit 1; \
	  fi; \
	fi

$(VENV)/.stamp: requirements/ci.txt
	@test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -r requirements/ci.txt
	@touch $@

venv: apt $(VENV)/.stamp

deps: apt venv

$(BUILD)/CMakeCache.txt: CMakeLists.txt | venv
	$(CMAKE) -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=Release -DPython_EXECUTABLE=$(abspath $(VPY)) \
	  -DPADPOSE_BUILD_TESTS=ON -DPADPOSE_BUILD_PYTHON=ON -DPADPOSE_WERROR=ON

build: deps $(BUILD)/CMakeCache.txt
	$(CMAKE) -S . -B $(BUILD) >/dev/null
	$(CMAKE) --build $(BUILD) -j$(JOBS)

selftest: build
	$(BUILD)/padpose_selftest

test: build
	cd $(BUILD) && ctest --output-on-failure

pytest: build
	PYTHONPATH=$(BUILD)/python $(VPY) -m pytest -q tests

sanitize: deps
	PYTHON=$(abspath $(VPY)) JOBS=$(JOBS) tools/sanitize.sh 60

demo: build
	PYTHONPATH=$(BUILD)/python $(VPY) -m padpose demo --out out/demo

bench: build
	PYTHONPATH=$(BUILD)/python $(VPY) tools/bench_core.py

eval: build
	PYTHONPATH=$(BUILD)/python $(VPY) -m padpose eval --suite paper --out out/eval

wheel: deps
	$(VPY) -m pip wheel --no-deps --no-build-isolation -w dist .

deb:
	tools/build_deb.sh

clean:
	rm -rf $(BUILD) build-sanitize dist out
