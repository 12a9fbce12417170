#!/usr/bin/env bash
# Runs Mosquitto for `make run`: users and passwords (run/credentials, made once), the hashed password
# file and the ACL generated from the event registry, the TLS certificates when [mosquitto] tls_port is
# set, and run/mosquitto/mosquitto.conf: the password listener on 127.0.0.1 at the [broker] port, the
# TLS listener at [mosquitto] tls_bind:tls_port, persistence under run/ so sessions survive a restart.
set -euo pipefail
cd "$(dirname "$0")/../.."
# under systemd (FGC_RUN_DIR=%S/fgc) or a test rig: the broker's files and the credentials live there
if [[ -n "${FGC_RUN_DIR:-}" ]]; then
  export FGC_MOSQUITTO__DIR="${FGC_MOSQUITTO__DIR:-$FGC_RUN_DIR/mosquitto}"
  export FGC_MOSQUITTO__TLS_DIR="${FGC_MOSQUITTO__TLS_DIR:-$FGC_RUN_DIR/tls}"
  export FGC_BROKER__CREDENTIALS_DIR="${FGC_BROKER__CREDENTIALS_DIR:-$FGC_RUN_DIR/credentials}"
fi
conf=$(.venv/bin/python -m fgc_common.provision broker)
exec mosquitto -c "$conf"
