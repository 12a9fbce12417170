#!/usr/bin/env bash
# Runs Mosquitto for `make run` on the host/port of the rig config's [broker] table,
# with persistence under run/ so sessions survive a broker restart.
set -euo pipefail
cd "$(dirname "$0")/../.."
read -r host port < <(.venv/bin/python -c \
  "from fgc_common.config import load_common; b = load_common().broker; print(b.host, b.port)")
mkdir -p run/mosquitto
# `user`: as root, mosquitto would otherwise drop to a user that cannot write run/mosquitto
{
  cat deploy/mosquitto/test.conf
  echo "listener $port $host"
  echo "persistence_location $PWD/run/mosquitto/"
  echo "user $(id -un)"
} > run/mosquitto/mosquitto.conf
exec mosquitto -c run/mosquitto/mosquitto.conf
