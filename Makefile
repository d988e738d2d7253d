# padpose: `make demo` runs the main job on a built-in default; `make test` builds and runs the tests.
# Each target installs only what it needs: Debian packages (when root; otherwise it prints the exact
# apt-get line), a venv, the build.
#   demo:       requirements/apt-build.txt + requirements/demo.txt (numpy, pyyaml, onnxruntime, pymavlink)
#   test, deb:  + requirements/apt-test.txt + requirements/ci.txt (pytest, torch, onnx, MAVProxy, ...)
#   cross:      + requirements/apt-cross.txt (mmdebstrap, qemu-user-static)
#   sanitize:   + requirements/apt-sanitize.txt (clang, libclang-rt-14-dev: ASan, UBSan, libFuzzer)
SHELL := /bin/bash
PYTHON ?= /usr/bin/python3
VENV := .venv
VPY := $(VENV)/bin/python
BUILD := build
JOBS ?= 2
CMAKE ?= $(shell command -v /usr/bin/cmake || command -v cmake)
apt_list = $(shell cat $(addprefix requirements/apt-,$(addsuffix .txt,$(1))) | sed 's/\#.*//' | xargs)
PYTEST := PYTHONPATH=$(BUILD)/python PADPOSE_BUILD_DIR=$(abspath $(BUILD)) $(VPY) -m pytest -p no:cacheprovider
# pytest's own progress (a line per test file) and the slowest tests at the end
PYTEST_SHOW := --durations=15 --durations-min=5

.PHONY: all apt-build apt-test apt-cross apt-sanitize venv-demo venv-test build build-core test test-slow test-all \
        selftest pytest sanitize fuzz demo bench eval wheel deb cross clean help

all: build

help:
	@echo "make demo       - render a simulated descent and run the whole pipeline on it (out/demo/)"
	@echo "make test       - build, run the C++ selftest and the Python tests (about 15 min on 2 cores)"
	@echo "make test-slow  - the long accuracy and packaging tests (pytest -m slow; CI runs both)"
	@echo "make test-all   - both"
	@echo "make sanitize   - the core under ASan + UBSan: selftest, 6000 fixed-seed libFuzzer inputs, the bindings (CI)"
	@echo "make fuzz       - the same, fuzzing for FUZZ_SECONDS (default 1800) from a new seed: looks for new failures"
	@echo "make bench      - speed benchmarks (corners + pose per frame, one thread)"
	@echo "make eval       - the paper's tables on rendered suites"
	@echo "make wheel      - build the Python wheel with scikit-build-core"
	@echo "make deb        - build the Debian packages and check them in a temporary root (tools/build_deb.sh)"
	@echo "make cross      - cross-build for arm64 and armhf, tested under qemu (root; tools/cross_build.sh)"

# apt_install LISTS: install the missing packages of requirements/apt-<LIST>.txt (root), else print the line.
define apt_install
	@missing=$$(for p in $(call apt_list,$(1)); do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q "install ok installed" || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    echo "installing Debian packages:" $$missing; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing; \
	  else \
	    echo "missing Debian packages; run:  sudo apt-get install -y --no-install-recommends" $$missing; exit 1; \
	  fi; \
	fi
endef

apt-build:
	$(call apt_install,build)
apt-test: apt-build
	$(call apt_install,test)
apt-cross: apt-test
	$(call apt_install,cross)
apt-sanitize: apt-test
	$(call apt_install,sanitize)

$(VENV)/.demo-stamp: requirements/demo.txt | apt-build
	@test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install -q --disable-pip-version-check -r requirements/demo.txt
	@touch $@

$(VENV)/.test-stamp: requirements/ci.txt requirements/demo.txt | apt-test
	@test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install -q --disable-pip-version-check -r requirements/ci.txt
	@touch $@ $(VENV)/.demo-stamp

venv-demo: apt-build $(VENV)/.demo-stamp
venv-test: apt-test $(VENV)/.test-stamp

$(BUILD)/CMakeCache.txt: CMakeLists.txt | $(VENV)/.demo-stamp
	$(CMAKE) -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=Release -DPython_EXECUTABLE=$(abspath $(VPY)) \
	  -DPADPOSE_BUILD_TESTS=ON -DPADPOSE_BUILD_PYTHON=ON -DPADPOSE_WERROR=ON

# The demo needs only the Python module (the core linked into it); the tests need everything.
# The venv then runs the build tree's package: `. .venv/bin/activate` gives `padpose` and `python -m padpose...`.
build-core: venv-demo $(BUILD)/CMakeCache.txt
	$(CMAKE) -S . -B $(BUILD) >/dev/null
	$(CMAKE) --build $(BUILD) -j$(JOBS) --target _core
	@$(VPY) -c 'import site, sys; open(site.getsitepackages()[0] + "/padpose-build.pth", "w").write(sys.argv[1] + "\n")' \
	  $(abspath $(BUILD))/python
	@printf '#!/bin/sh\n# padpose from the build tree (make demo / make build)\nexec %s -m padpose "$$@"\n' \
	  "$(abspath $(VPY))" > $(VENV)/bin/padpose && chmod +x $(VENV)/bin/padpose

build: venv-test build-core
	$(CMAKE) --build $(BUILD) -j$(JOBS)

selftest: build
	cd $(BUILD) && ctest --output-on-failure -E '^pytest$$'

# `make test`: the C++ selftest (one ctest entry per concept), then pytest in two passes: first every test
# that does not depend on the wall clock, in $(JOBS) worker processes (pytest-xdist, each test file on one
# worker); then the tests marked realtime (a real MAVLink peer, the SITL autopilot, paced sources) on their
# own, so that no other test competes with their clock. Both passes always run; make fails if either does.
# The tests marked slow (long accuracy runs, the Debian packages) are `make test-slow`, in $(JOBS) workers.
PYTEST_PAR := -n $(JOBS) --dist loadfile
define pytest_two_passes
	rc=0; $(PYTEST) $(PYTEST_SHOW) $(PYTEST_PAR) -m "$(1)not realtime" tests || rc=$$?; \
	$(PYTEST) $(PYTEST_SHOW) -m "$(1)realtime" tests || rc=$$?; exit $$rc
endef

test: selftest
	$(call pytest_two_passes,not slow and )

test-slow: build
	$(PYTEST) $(PYTEST_SHOW) $(PYTEST_PAR) -m slow tests

test-all: selftest
	$(call pytest_two_passes,)

pytest: build
	$(PYTEST) -q tests

# tools/sanitize.sh: its own build folder (build-sanitize), then selftest, fuzzing and the bindings under ASan + UBSan.
# sanitize (CI) runs the same 6000 inputs from seed 1 each time; fuzz explores from a new seed for FUZZ_SECONDS.
FUZZ_SECONDS ?= 1800
sanitize: apt-sanitize venv-test
	PYTHON=$(abspath $(VPY)) JOBS=$(JOBS) FUZZ_RUNS=6000 FUZZ_SEED=1 tools/sanitize.sh

fuzz: apt-sanitize venv-test
	PYTHON=$(abspath $(VPY)) JOBS=$(JOBS) tools/sanitize.sh $(FUZZ_SECONDS)

demo: build-core
	PYTHONPATH=$(BUILD)/python $(VPY) -m padpose demo --out out/demo

bench: build
	PYTHONPATH=$(BUILD)/python $(VPY) tools/bench_core.py

eval: build-core
	PYTHONPATH=$(BUILD)/python $(VPY) -m padpose eval --suite paper --out out/eval

wheel: venv-test
	$(VPY) -m pip wheel --no-deps --no-build-isolation -w dist .

deb: apt-test
	tools/build_deb.sh

cross: apt-cross
	env PATH=/usr/sbin:/usr/bin:/sbin:/bin tools/cross_build.sh arm64 armhf

clean:
	rm -rf $(BUILD) build-sanitize dist out
