# fgc — the two commands a newcomer needs: `make run` (the rig in simulation) and `make test`.
SHELL := /bin/bash
CONFIG ?= config/sim.toml
export FGC_CONFIG := $(CONFIG)
PY := .venv/bin/python
CAMERA_BUILD := build/camera_service
BROKER_HOST = $(shell $(PY) -c "from fgc_common.config import load_common; print(load_common().broker.host)")
BROKER_PORT = $(shell $(PY) -c "from fgc_common.config import load_common; print(load_common().broker.port)")

.PHONY: help setup build run trace control captures lint test test-cpp contracts bench generate asyncapi clean

help:
	@echo "make run       the whole rig in simulation (broker, motor-sim, services, fake cameras)"
	@echo "make trace     every event live (mosquitto_sub -v -t 'fgc/#')"
	@echo "make control ARGS='point 135'   send a control request (scan | point H | pause | resume | interval S)"
	@echo "make captures  list the captures the recorder holds"
	@echo "make lint      ruff (lint + format check) and mypy (strict for fgc_common and the pure cores); part of make test"
	@echo "make test      every test, with the real broker, simulators and fake cameras"
	@echo "make contracts the per-service contract matrix alone (tests/contracts; also part of make test)"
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

# every file derived from the code: asyncapi.yaml, the C++ header, the error schema's codes, the docs' tables
generate: setup
	$(PY) -m fgc_common.codegen

asyncapi: generate

test-cpp: build
	@if [ -d $(CAMERA_BUILD) ]; then ctest --test-dir $(CAMERA_BUILD) --output-on-failure; fi

lint: setup
	.venv/bin/ruff check services tests benchmarks
	.venv/bin/ruff format --check services tests benchmarks
	.venv/bin/mypy

test: lint build test-cpp
	.venv/bin/pytest -q tests

# every consumer against every schema example, every publisher's topics/QoS/retain, on a real broker
contracts: build
	.venv/bin/pytest -q tests/contracts

bench: build
	@for b in benchmarks/[!_]*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf build run .pytest_cache
