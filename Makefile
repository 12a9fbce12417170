# fgc — the two commands a newcomer needs: `make run` (the rig in simulation) and `make test`.
SHELL := /bin/bash
CONFIG ?= config/sim.toml
export FGC_CONFIG := $(CONFIG)
PY := .venv/bin/python
CAMERA_BUILD := build/camera_service
BROKER_HOST = $(shell $(PY) -c "from fgc_common.config import load_common; print(load_common().broker.host)")
BROKER_PORT = $(shell $(PY) -c "from fgc_common.config import load_common; print(load_common().broker.port)")

CAMERA_SRC := services/camera_service
# the sanitizer builds of the camera-service's unit tests: ASan+UBSan, and TSan for its threads
SANITIZERS := address thread
CAMERA_CXX := $(shell find $(CAMERA_SRC)/src $(CAMERA_SRC)/tests \( -name '*.cpp' -o -name '*.hpp' \) -not -path '*/generated/*' | sort)

.PHONY: help setup build build-sanitizers run trace control captures lint lint-cpp test test-cpp bench generate asyncapi clean

help:
	@echo "make run       the whole rig in simulation (broker, motor-sim, services, fake cameras)"
	@echo "make trace     every event live (mosquitto_sub -v -t 'fgc/#')"
	@echo "make control ARGS='point 135'   send a control request (scan | point H | pause | resume | interval S)"
	@echo "make captures  list the captures the recorder holds"
	@echo "make lint      ruff (lint + format check), clang-format and clang-tidy; part of make test"
	@echo "make test      every test, with the real broker, simulators and fake cameras"
	@echo "make bench     benchmarks (figures, not pass/fail)"

setup:
	@bash deploy/scripts/setup.sh

build: setup
	@if [ -f services/camera_service/CMakeLists.txt ]; then \
	  cmake -S services/camera_service -B $(CAMERA_BUILD) -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo >/dev/null && \
	  cmake --build $(CAMERA_BUILD); fi

run: build
	@mkdir -p run data
	.venv/bin/honcho -d . -f deploy/Procfile start

trace: setup
	mosquitto_sub -h $(BROKER_HOST) -p $(BROKER_PORT) -v -t 'fgc/#'

control: setup
	.venv/bin/fgc control $(ARGS)

captures: setup
	.venv/bin/fgc recorder captures

# every file derived from the registry: asyncapi.yaml, the camera-service's C++ header, the error schema's codes
generate: setup
	$(PY) -m fgc_common.codegen

asyncapi: generate

# build/camera_service-address, build/camera_service-thread: clang (its sanitizers; GCC 12 -O1 + ASan warns
# falsely inside std::regex), -O1 so the sanitizers see the code as written
build-sanitizers: setup
	@for s in $(SANITIZERS); do \
	  cmake -S $(CAMERA_SRC) -B $(CAMERA_BUILD)-$$s -G Ninja -DCMAKE_BUILD_TYPE=Debug -DCMAKE_CXX_COMPILER=clang++ \
	    -DCMAKE_CXX_FLAGS_DEBUG="-O1 -g" -DFGC_SANITIZE=$$s >/dev/null && \
	  cmake --build $(CAMERA_BUILD)-$$s --target fgc-camera-service-tests || exit 1; done

test-cpp: build build-sanitizers
	ctest --test-dir $(CAMERA_BUILD) --output-on-failure
	@for s in $(SANITIZERS); do echo "== unit tests under -fsanitize=$$s"; \
	  ctest --test-dir $(CAMERA_BUILD)-$$s --output-on-failure || exit 1; done

lint: setup lint-cpp
	.venv/bin/ruff check services tests benchmarks
	.venv/bin/ruff format --check services tests benchmarks

# clang-tidy needs the compile commands of a configured build (the header it checks is generated too)
lint-cpp: setup
	@clang-format --dry-run --Werror $(CAMERA_CXX)
	@cmake -S $(CAMERA_SRC) -B $(CAMERA_BUILD) -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo >/dev/null
	run-clang-tidy -quiet -p $(CAMERA_BUILD) '$(CURDIR)/$(CAMERA_SRC)/src/.*\.cpp$$' >$(CAMERA_BUILD)/clang-tidy.log 2>&1 \
	  || { sed 's/\x1b\[[0-9;]*m//g' $(CAMERA_BUILD)/clang-tidy.log | grep -E -A3 'error:|warning:'; exit 1; }

test: lint build test-cpp
	.venv/bin/pytest -q tests

bench: build
	@for b in benchmarks/[!_]*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf build run .pytest_cache
