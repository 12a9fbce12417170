#!/usr/bin/env bash
# Purpose: broker health check that means it: a real MQTT round trip on the broker's own listener as the
# read-only user broker_health: connect (the password is checked), subscribe, and exit on the broker's
# SUBACK (-E). A broker that accepts TCP but does not serve MQTT, or that refuses its users, fails.
# The password goes to mosquitto_sub in its options file ($XDG_CONFIG_HOME/mosquitto_sub, 0600 in a
# private temporary directory), never on its command line, which every process on the host sees in ps.
set -euo pipefail
port="${FGC_BROKER__PORT:-1883}"
user="${FGC_BROKER_HEALTH_USER:-broker_health}"
password_file="${FGC_BROKER_HEALTH_PASSWORD_FILE:-/run/fgc/credentials/$user.password}"
umask 077
options=$(mktemp -d "${TMPDIR:-/tmp}/broker-health.XXXXXX")
trap 'rm -rf "$options"' EXIT
printf -- '-P %s\n' "$(cat "$password_file")" >"$options/mosquitto_sub"
XDG_CONFIG_HOME=$options mosquitto_sub -h 127.0.0.1 -p "$port" -u "$user" -t "fgc/health/$user" -E -W 4
