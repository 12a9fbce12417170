# fgc — the two commands a newcomer needs: `make run` (the rig in simulation) and `make test`.
SHELL := /bin/bash
CONFIG ?= config/sim.toml
export FGC_CONFIG := $(CONFIG)
PY := .venv/bin/python
CAMERA_BUILD := build/camera_service
BROKER_HOST = $(shell $(PY) -c "from fgc_common.config import load_common; print(load_common().broker.host)")
BROKER_PORT = $(shell $(PY) -c "from fgc_common.config import load_common; print(load_common().broker.port)")

.PHONY: help setup build run trace control captures lint test test-cpp bench generate asyncapi clean \
        docker-engine base-image wheelhouse images compose-secrets compose-sim compose-rig test-compose

help:
	@echo "make run       the whole rig in simulation (broker, motor-sim, services, fake cameras)"
	@echo "make trace     every event live (mosquitto_sub -v -t 'fgc/#')"
	@echo "make control ARGS='point 135'   send a control request (scan | point H | pause | resume | interval S)"
	@echo "make captures  list the captures the recorder holds"
	@echo "make lint      ruff (lint + format check); part of make test"
	@echo "make test      every test, with the real broker, simulators and fake cameras"
	@echo "make bench     benchmarks (figures, not pass/fail)"
	@echo "make compose-sim   the simulation in Docker (docker compose -f deploy/compose.yaml --profile sim up)"
	@echo "make compose-rig   the real rig in Docker, detached (deploy/.env: FGC_SERIAL_DEVICE, FGC_CONFIG_FILE)"
	@echo "make images [TAG=dev]   build every image offline (base-image + wheelhouse first)"
	@echo "make test-compose  build every image cold and warm, run the sim profile and check it (docs/deploy.md)"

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

bench: build
	@for b in benchmarks/[!_]*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

# ---- Docker compose (docs/deploy.md "Docker compose") ----------------------------------------------------
TAG ?= dev
# broker access control: with `make credentials`' files present, the secrets override joins in by itself
COMPOSE = docker compose -f deploy/compose.yaml $(if $(wildcard run/credentials/*.password),-f deploy/compose.credentials.yaml)
# `make compose-rig CONFIG=config/my-rig.toml` mounts that TOML (else FGC_CONFIG_FILE or config/sim.toml)
COMPOSE_ENV = FGC_IMAGE_TAG=$(TAG) $(if $(filter command line,$(origin CONFIG)),FGC_CONFIG_FILE=$(abspath $(CONFIG)))

docker-engine:
	@bash deploy/scripts/docker-engine.sh --start

base-image: docker-engine
	@bash deploy/scripts/base-image.sh

wheelhouse: setup
	@bash deploy/scripts/wheelhouse.sh

images: base-image wheelhouse
	$(COMPOSE_ENV) $(COMPOSE) --profile sim --profile rig build

compose-secrets:
	@if [ -d run/credentials ]; then bash deploy/scripts/compose-secrets.sh; fi

compose-sim: images compose-secrets
	$(COMPOSE_ENV) $(COMPOSE) --profile sim up

compose-rig: images compose-secrets
	$(COMPOSE_ENV) $(COMPOSE) --profile rig up -d

test-compose: setup docker-engine base-image wheelhouse
	.venv/bin/python -m tests.compose.stack_check

clean:
	rm -rf build run .pytest_cache
