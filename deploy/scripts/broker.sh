#!/usr/bin/env bash
# Runs Mosquitto for `make run` and fgc-broker.service: users and passwords (run/credentials, made once),
# the hashed password files and the ACL generated from the event registry, the TLS certificates when
# [mosquitto] tls_port is set (renewed before they lapse), and mosquitto.conf: the password listener on
# 127.0.0.1 at the [broker] port, the TLS listener (people only) at [mosquitto] tls_bind:tls_port,
# persistence so sessions survive a restart.
#
# FGC_BROKER_CONF set: someone with the rights did all that already (systemd's ExecStartPre=+ as root,
# run.sh as root for a broker running as its own user fgc-broker): only start Mosquitto on that file.
set -euo pipefail
cd "$(dirname "$0")/../.."
if [[ -n "${FGC_BROKER_CONF:-}" ]]; then
  exec mosquitto -c "$FGC_BROKER_CONF"
fi
# a test rig (FGC_RUN_DIR): the broker's files and the credentials live there
if [[ -n "${FGC_RUN_DIR:-}" ]]; then
  export FGC_MOSQUITTO__DIR="${FGC_MOSQUITTO__DIR:-$FGC_RUN_DIR/mosquitto}"
  export FGC_MOSQUITTO__TLS_DIR="${FGC_MOSQUITTO__TLS_DIR:-$FGC_RUN_DIR/tls}"
  export FGC_BROKER__CREDENTIALS_DIR="${FGC_BROKER__CREDENTIALS_DIR:-$FGC_RUN_DIR/credentials}"
fi
conf=$(.venv/bin/python -m fgc_common.provision broker)
exec mosquitto -c "$conf"
