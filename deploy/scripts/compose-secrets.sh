#!/usr/bin/env bash
# Purpose: stage the bus credentials for deploy/compose.yaml (`make compose-secrets`). Runs `make
# credentials`' provisioning for the compose broker: every missing password in [broker] credentials_dir
# (kept afterwards, shared with `make run`, so `make trace` and `make control` work against either),
# plus the read-only user broker_health for the broker's own health check; then the broker's
# container.conf (password listener on 127.0.0.1:$FGC_BROKER_PORT, no TLS listener: docs/deploy.md),
# password file and ACL. Compose mounts a secret file as it is on the host, and those files are 0600 for
# their creator, so each is copied into $FGC_COMPOSE_SECRETS owned by the container user that reads it
# (10001: the fgc services, 10002: the broker), mode 0400. Re-run after a password rotation or a change
# of FGC_BROKER_PORT. Needs root (chown).
#
# usage: compose-secrets.sh   (env or deploy/.env: FGC_BROKER_PORT=1883, FGC_CONFIG_FILE (the rig TOML),
#                              FGC_COMPOSE_SECRETS=../run/compose-secrets, both relative to deploy/ as in
#                              compose.yaml; env only: FGC_COMPOSE_EXTRA_VIEWERS=a,b)
set -euo pipefail
cd "$(dirname "$0")/../.."
if [[ $(id -u) -ne 0 ]]; then
  echo "compose-secrets: needs root (the staged files are chowned to the containers' users)" >&2
  exit 1
fi
py=.venv/bin/python
[[ -x $py ]] || bash deploy/scripts/setup.sh rig
# what compose itself will read from deploy/.env (unless the environment says otherwise)
from_env_file() { [[ -f deploy/.env ]] && sed -n "s/^$1=//p" deploy/.env | tail -1 | tr -d "\"'" || true; }
: "${FGC_BROKER_PORT:=$(from_env_file FGC_BROKER_PORT)}"
: "${FGC_COMPOSE_SECRETS:=$(from_env_file FGC_COMPOSE_SECRETS)}"
config_file="${FGC_CONFIG_FILE:-$(from_env_file FGC_CONFIG_FILE)}"
if [[ -n $config_file ]]; then # relative to deploy/, as in compose.yaml
  [[ $config_file == /* ]] || config_file="deploy/$config_file"
  export FGC_CONFIG="$config_file"
fi
secrets_dir="${FGC_COMPOSE_SECRETS:-../run/compose-secrets}" # relative to deploy/, as in compose.yaml
[[ $secrets_dir == /* ]] || secrets_dir="deploy/$secrets_dir"
out=$(realpath -m "$secrets_dir")
port="${FGC_BROKER_PORT:-1883}"

# the rig's viewers + broker_health (+ extra): read-only users, provisioned like every other
viewers=$($py - "${FGC_COMPOSE_EXTRA_VIEWERS:-}" <<'PY'
import json, sys
from fgc_common.config import load_config
from fgc_common.provision import MosquittoSettings
viewers = list(load_config("mosquitto", MosquittoSettings).service.viewers)
extra = [v for v in sys.argv[1].split(",") if v]
print(json.dumps(list(dict.fromkeys([*viewers, "broker_health", *extra]))))
PY
)
export FGC_BROKER__PORT="$port" FGC_MOSQUITTO__DIR="$out/mosquitto" FGC_MOSQUITTO__TLS_PORT=0 \
  FGC_MOSQUITTO__VIEWERS="$viewers"
$py -m fgc_common.provision credentials >&2
$py -m fgc_common.provision conf >/dev/null
creds=$($py -c 'from fgc_common.config import load_common; print(load_common().broker.credentials_dir)')
# the dashboard's operator login: made here once (0600), as the dashboard itself would on first start
$py -c 'import sys; from dashboard.auth import load_or_create_password; load_or_create_password(sys.argv[1])' \
  "$creds/dashboard_login.password" 2>/dev/null

install -d -m 0755 "$out/broker" "$out/services"
stage() { install -m "$4" -o "$3" -g "$3" "$1" "$2"; }
stage "$out/mosquitto/container.conf" "$out/broker/mosquitto.conf" 10002 0444
stage "$out/mosquitto/passwd" "$out/broker/passwd" 10002 0400
stage "$out/mosquitto/acl" "$out/broker/acl" 10002 0400
stage "$creds/broker_health.password" "$out/broker/broker_health.password" 10002 0400
users=(recorder scheduler motor_gateway camera_service dashboard dashboard_control dashboard_login)
users+=(encoder_worker_0 encoder_worker_1 encoder_worker_2 encoder_worker_3)
for u in "${users[@]}"; do stage "$creds/$u.password" "$out/services/$u.password" 10001 0400; done
echo "compose-secrets: broker config (port $port), password file, ACL and ${#users[@]} service passwords in $out" >&2
