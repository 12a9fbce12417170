#!/usr/bin/env bash
# Purpose: run Mosquitto in the broker container on the mounted config: fgc_common.provision's
# container.conf (deploy/mosquitto/test.conf's settings, the password listener on 127.0.0.1 at the
# [broker] port, the password file and ACL under /etc/fgc/mosquitto, persistence in /var/lib/mosquitto,
# no anonymous clients), staged by deploy/scripts/compose-secrets.sh. Host networking: the listener is
# the host's. The config is rendered for one port: refuse to start when compose says another.
set -euo pipefail
conf=/etc/fgc/mosquitto/mosquitto.conf
port="${FGC_BROKER__PORT:-1883}"
if [[ ! -r $conf ]]; then
  echo "fgc-broker: no $conf (run make compose-secrets: it stages the broker's config and credentials)" >&2
  exit 2
fi
if ! grep -qE "^listener $port( |$)" "$conf"; then
  echo "fgc-broker: $conf does not listen on port $port (FGC_BROKER_PORT); re-run make compose-secrets" >&2
  exit 2
fi
echo "fgc-broker: $(grep -cE '^listener ' "$conf") listener(s), port $port, persistence /var/lib/mosquitto" >&2
exec mosquitto -c "$conf" "$@"
