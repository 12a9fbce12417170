#!/usr/bin/env bash
# Purpose: broker health check that means it: a real MQTT round trip on the broker's own listener —
# connect, subscribe to the retained $SYS/broker/version and receive it. A broker that accepts TCP but
# does not serve MQTT fails. With access control, FGC_BROKER_HEALTH_USER and its password file are used.
set -euo pipefail
port="${FGC_BROKER__PORT:-1883}"
host="${FGC_BROKER_BIND:-127.0.0.1}"
[[ $host == 0.0.0.0 ]] && host=127.0.0.1
auth=()
if [[ -n ${FGC_BROKER_HEALTH_USER:-} ]]; then
  auth=(-u "$FGC_BROKER_HEALTH_USER" -P "$(cat "${FGC_BROKER_HEALTH_PASSWORD_FILE:?}")")
fi
# shellcheck disable=SC2016  # $SYS is the topic's literal name
exec mosquitto_sub -h "$host" -p "$port" "${auth[@]}" -i "fgc-broker-health-$$" -t '$SYS/broker/version' -C 1 -W 4
