#!/usr/bin/env bash
# Installs what fgc needs on Debian 12 (apt packages when root and missing, a venv in .venv/), in two sets:
#   rig  what the rig runs (`make run`, the systemd units): Mosquitto, Aravis and the fake cameras of the
#        simulation, what the camera-service's build needs, and a venv with the runtime lock only
#   dev  the rig's set plus development and `make test`: the test lock (pytest, ruff, mypy, Playwright, ...),
#        clang's sanitizers and linters, Chromium for the browser tests, djxl and an independent Aravis client
# Python packages come only from the hash-locked requirements/*.txt (`make lock` writes them from
# pyproject.toml): `pip --require-hashes --only-binary :all:`, so nothing is resolved here, a file whose hash
# differs is refused and no package's build code runs. Idempotent and quick when everything is there.
#
# usage: setup.sh [rig|dev]   (default dev; the Makefile passes rig for the rig's own goals: docs/deploy.md)
set -euo pipefail
cd "$(dirname "$0")/../.."
set_name="${1:-dev}"
if [[ $set_name != rig && $set_name != dev ]]; then
  echo "setup: usage: setup.sh [rig|dev]" >&2
  exit 2
fi

RIG_PACKAGES=(
  mosquitto mosquitto-clients                      # the broker and make trace
  aravis-tools libaravis-dev                       # camera-service + arv-fake-gv-camera-0.8 (the simulation)
  nlohmann-json3-dev libmosquitto-dev libtoml11-dev libvalijson-dev
  libgtest-dev                                     # the camera-service's CMakeLists configures its unit tests too
  libsystemd-dev                                   # camera-service: sd_notify
  cmake ninja-build pkg-config g++ make
  python3-venv iproute2                            # the venv; ip: the fake cameras' loopback addresses
)
DEV_PACKAGES=(
  python3-gi gir1.2-aravis-0.8                     # an independent Aravis client for tests
  libjxl-tools                                     # djxl: an independent JPEG XL decoder for tests
  clang libclang-rt-14-dev clang-format clang-tidy # camera-service: sanitizers, fuzzing, lint
  systemd-container                                # tests/supervision: the units booted under a real systemd (nspawn)
  chromium                                         # the dashboard's browser tests (Playwright drives it)
  libnss3-tools                                    # certutil: the test CA in a Chromium profile's NSS database (HTTPS)
)
wanted=("${RIG_PACKAGES[@]}")
if [[ $set_name == dev ]]; then wanted+=("${DEV_PACKAGES[@]}"); fi

missing=()
for p in "${wanted[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  if [[ $(id -u) -eq 0 ]]; then
    echo "setup: installing ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  else
    echo "setup: missing Debian packages: ${missing[*]}" >&2
    echo "setup: run as root, or: sudo apt-get install ${missing[*]}" >&2
    exit 1
  fi
fi

PY=${PYTHON:-python3}
if [[ ! -x .venv/bin/python ]]; then
  "$PY" -m venv .venv
fi
# a lock older than pyproject.toml's lists still installs (what it pins); the tests say the same louder
.venv/bin/python deploy/scripts/lock.py --check || echo "setup: run make lock to refresh requirements/*.txt" >&2

lock=requirements/runtime.txt
if [[ $set_name == dev ]]; then lock=requirements/test.txt; fi
stamp=.venv/.fgc-installed
digest() { cat requirements/build.txt "$1" pyproject.toml | sha256sum | cut -d' ' -f1; }
want="$set_name $(digest "$lock")"
# the dev set holds the rig's (the runtime pins are a subset of the test lock's): a dev venv serves make run
if [[ ! -f $stamp ]] || ! grep -qxF "$want" "$stamp"; then
  pip=(.venv/bin/pip --disable-pip-version-check -q)
  locked=(--require-hashes --only-binary :all:)
  echo "setup: the $set_name set into .venv ($lock)"
  "${pip[@]}" install "${locked[@]}" -r requirements/build.txt # pip itself and the build backend
  "${pip[@]}" install "${locked[@]}" -r "$lock"
  # fgc itself, editable (services/ as it is in the checkout); its dependencies are the lock's
  "${pip[@]}" install --no-deps --no-build-isolation -e .
  echo "$want" >"$stamp"
  if [[ $set_name == dev ]]; then echo "rig $(digest requirements/runtime.txt)" >>"$stamp"; fi
fi
