#!/usr/bin/env bash
# Purpose: run Mosquitto in the broker container: deploy/mosquitto/test.conf (the settings `make run` and the
# tests use: persistence, queue limits) plus this deployment's listener, persistence in the broker volume,
# and, when FGC_BROKER_PASSWORD_FILE and FGC_BROKER_ACL_FILE name mounted files, the password file and ACL
# (and no anonymous access). Host networking: the listener is FGC_BROKER_BIND:FGC_BROKER__PORT on the host.
set -euo pipefail
port="${FGC_BROKER__PORT:-1883}"
bind="${FGC_BROKER_BIND:-127.0.0.1}"
conf=/run/fgc/mosquitto.conf
passwd="${FGC_BROKER_PASSWORD_FILE:-}"
acl="${FGC_BROKER_ACL_FILE:-}"
{
  if [[ -n $passwd || -n $acl ]]; then
    for f in "$passwd" "$acl"; do
      [[ -r $f ]] || { echo "fgc-broker: $f is not a readable file" >&2; exit 2; }
    done
    grep -v '^[[:space:]]*allow_anonymous' /etc/fgc/mosquitto-base.conf
    echo "allow_anonymous false"
    echo "password_file $passwd"
    echo "acl_file $acl"
  else
    cat /etc/fgc/mosquitto-base.conf
  fi
  echo "listener $port $bind"
  echo "persistence_location /var/lib/mosquitto/"
} >"$conf"
echo "fgc-broker: listener $bind:$port, persistence /var/lib/mosquitto, $([[ -n $passwd ]] && echo "password file + ACL" || echo "anonymous access as in test.conf")" >&2
exec mosquitto -c "$conf" "$@"
