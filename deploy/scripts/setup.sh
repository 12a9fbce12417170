#!/usr/bin/env bash
# Installs what fgc needs on Debian 12: apt packages (when root and missing), a venv with the Python
# packages, and nothing else. Idempotent and quick when everything is there already.
set -euo pipefail
cd "$(dirname "$0")/../.."

APT_PACKAGES=(
  mosquitto mosquitto-clients                      # the broker and make trace
  aravis-tools libaravis-dev                       # camera-service + arv-fake-gv-camera-0.8
  python3-gi gir1.2-aravis-0.8                     # an independent Aravis client for tests
  libjxl-tools                                     # djxl: an independent JPEG XL decoder for tests
  nlohmann-json3-dev libmosquitto-dev libtoml11-dev libvalijson-dev libgtest-dev
  cmake ninja-build pkg-config g++ make
  clang libclang-rt-14-dev clang-format clang-tidy # camera-service: sanitizers, fuzzing, lint
  libsystemd-dev                                   # camera-service: sd_notify
  python3-venv iproute2
  systemd-container                                # tests/supervision: the units booted under a real systemd (nspawn)
  chromium                                         # the dashboard's browser tests (Playwright drives it)
)

missing=()
for p in "${APT_PACKAGES[@]}"; do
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
stamp=.venv/.fgc-installed
want=$(sha256sum pyproject.toml | cut -d' ' -f1)
if [[ ! -f $stamp || $(cat "$stamp") != "$want" ]]; then
  .venv/bin/pip install -q --upgrade pip
  .venv/bin/pip install -q -e ".[test]"
  echo "$want" > "$stamp"
fi
