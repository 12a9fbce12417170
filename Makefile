# fgc — the two commands a newcomer needs: `make run` (the rig in simulation) and `make test`.
SHELL := /bin/bash
CONFIG ?= config/sim.toml
export FGC_CONFIG := $(CONFIG)
PY := .venv/bin/python
CAMERA_BUILD := build/camera_service
BROKER_HOST = $(shell $(PY) -c "from fgc_common.config import load_common; print(load_common().broker.host)")
BROKER_PORT = $(shell $(PY) -c "from fgc_common.config import load_common; print(load_common().broker.port)")

.PHONY: help setup build run trace control captures lint test test-cpp bench generate asyncapi clean

help:
	@echo "make run       the whole rig in simulation (broker, motor-sim, services, fake cameras)"
	@echo "make trace     every event live (mosquitto_sub -v -t 'fgc/#')"
	@echo "make control ARGS='point 135'   send a control request (scan | point H | pause | resume | interval S)"
	@echo "make captures  list the captures the recorder holds"
	@echo "make lint      ruff (lint + format check); part of make test"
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

test-cpp: build
	@if [ -d $(CAMERA_BUILD) ]; then ctest --test-dir $(CAMERA_BUILD) --output-on-failure; fi

lint: setup
	.venv/bin/ruff check services tests benchmarks
	.venv/bin/ruff format --check services tests benchmarks

test: lint build test-cpp
	.venv/bin/pytest -q tests

# every benchmark suite, one table, bench/results.json (ARGS='--only settle' or '--scale 0.3' for a quick look)
bench: build
	$(PY) benchmarks/run.py $(ARGS)

clean:
	rm -rf build run .pytest_cache
