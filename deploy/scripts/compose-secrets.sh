#!/usr/bin/env bash
# Purpose: stage the broker credentials of `make credentials` for deploy/compose.credentials.yaml. Compose
# mounts a secret file as it is on the host, and those files are 0600 for their creator, so each is
# copied to run/compose-secrets/ owned by the user that reads it in its container (10001: the fgc
# services, 10002: the broker), mode 0400. Re-run after rotating a password. Needs root (chown).
#
# usage: compose-secrets.sh   (sources: $FGC_CREDENTIALS_SRC or run/credentials, run/mosquitto/{passwd,acl})
set -euo pipefail
cd "$(dirname "$0")/../.."
src="${FGC_CREDENTIALS_SRC:-run/credentials}"
passwd="${FGC_BROKER_PASSWD_SRC:-run/mosquitto/passwd}"
acl="${FGC_BROKER_ACL_SRC:-run/mosquitto/acl}"
out=run/compose-secrets
users=(recorder scheduler encoder_worker camera_service motor_gateway viewer operator)

missing=()
for u in "${users[@]}"; do [[ -r $src/$u.password ]] || missing+=("$src/$u.password"); done
for f in "$passwd" "$acl"; do [[ -r $f ]] || missing+=("$f"); done
if ((${#missing[@]})); then
  echo "compose-secrets: missing ${missing[*]} (make credentials)" >&2
  exit 1
fi
install -d -m 0755 "$out"
stage() { install -m 0400 -o "$3" -g "$3" "$1" "$out/$2"; }
for u in "${users[@]}"; do stage "$src/$u.password" "$u.password" 10001; done
stage "$passwd" mosquitto.passwd 10002
stage "$acl" mosquitto.acl 10002
# the broker's health check logs in as the viewer: its own copy, readable by the broker's user
stage "$src/viewer.password" broker-health.password 10002
echo "compose-secrets: ${#users[@]} passwords, the broker's password file and ACL staged in $out"
