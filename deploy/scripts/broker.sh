#!/usr/bin/env bash
# Runs Mosquitto for `make run` on the host/port of the rig config's [broker] table,
# with persistence under run/ (or $FGC_RUN_DIR) so sessions survive a broker restart.
set -euo pipefail
cd "$(dirname "$0")/../.."
read -r host port < <(.venv/bin/python -c \
  "from fgc_common.config import load_common; b = load_common().broker; print(b.host, b.port)")
state="${FGC_RUN_DIR:-$PWD/run}/mosquitto"
mkdir -p "$state"
# `user`: as root, mosquitto would otherwise drop to a user that cannot write run/mosquitto
{
  cat deploy/mosquitto/test.conf
  echo "listener $port $host"
  echo "persistence_location $state/"
  echo "user $(id -un)"
} > "$state/mosquitto.conf"
exec mosquitto -c "$state/mosquitto.conf"
