#!/usr/bin/env bash
# `make run`: the whole rig as local processes under supervisord (deploy/supervisor/supervisord.conf).
# A process that dies is restarted (with backoff, up to a limit) while the others keep running; every
# program's output shows here prefixed with its name and is kept in run/logs/<program>.log; Ctrl-C,
# SIGTERM or SIGHUP stops the services first and the broker last, then exits 0.
#
# Environment: FGC_CONFIG (the rig file, default config/sim.toml), FGC_RUN_DIR (supervisor socket,
# pid file, logs and broker state; default run/). deploy/scripts/ctl.sh (`make status`) talks to it.
set -euo pipefail
cd "$(dirname "$0")/../.."
source deploy/scripts/supervisor-env.sh
if "$SUPERVISOR_BIN/supervisorctl" -c "$SUPERVISOR_CONF" pid >/dev/null 2>&1; then
  echo "run.sh: a supervisor already runs from $FGC_RUN_DIR (stop it first, or set FGC_RUN_DIR)" >&2
  exit 1
fi
# as root (FGC_RUN_AS_ONE_USER unset): every program its own OS user fgc-<name>, only its own
# passwords readable, when those users can run this checkout (docs/security.md, "OS users")
rm -f "$USERS_ENV"
if [[ $(id -u) -eq 0 && -z ${FGC_RUN_AS_ONE_USER:-} ]]; then
  "$FGC_PYTHON" -m fgc_common.confinement make-run-env "$FGC_ROOT" "$FGC_RUN_DIR" "$FGC_CONFIG" "$FGC_PYTHON" >"$USERS_ENV.tmp"
  mv "$USERS_ENV.tmp" "$USERS_ENV"
  # shellcheck source=/dev/null
  source "$USERS_ENV"
fi
# every broker user's password before any service starts (made once; the broker's passwd + ACL too),
# and each program's own in run/identity/<program>/, the only ones it is pointed at; a broker that
# runs as fgc-broker gets its files made here, as root (in the directories broker.sh would use)
if [[ ${FGC_USER_BROKER:-$FGC_USER} != "$FGC_USER" ]]; then
  FGC_BROKER_CONF=$(FGC_MOSQUITTO__DIR=${FGC_MOSQUITTO__DIR:-$FGC_RUN_DIR/mosquitto} \
    FGC_MOSQUITTO__TLS_DIR=${FGC_MOSQUITTO__TLS_DIR:-$FGC_RUN_DIR/tls} \
    FGC_BROKER__CREDENTIALS_DIR=${FGC_BROKER__CREDENTIALS_DIR:-$FGC_RUN_DIR/credentials} \
    "$FGC_PYTHON" -m fgc_common.provision make-run "$FGC_RUN_DIR/identity" --own --broker-owner "$FGC_USER_BROKER")
  echo "export FGC_BROKER_CONF=$FGC_BROKER_CONF" >>"$USERS_ENV"
  export FGC_BROKER_CONF
else
  "$FGC_PYTHON" -m fgc_common.provision make-run "$FGC_RUN_DIR/identity" >/dev/null
fi
export PYTHONUNBUFFERED=1  # each log line reaches the terminal when it is written
# the listener shows supervisord's own log from here on, not the previous runs' lines
FGC_SUPERVISOR_LOG_START=$(stat -c %s "$FGC_RUN_DIR/logs/supervisord.log" 2>/dev/null || echo 0)
export FGC_SUPERVISOR_LOG_START
if [[ -t 1 ]]; then export FGC_LOG_COLOUR=1; fi
# supervisord in a session of its own, and this script turns Ctrl-C, SIGTERM and a closed terminal
# (SIGHUP, which supervisord would take as "reload") into one orderly stop: SIGTERM to supervisord
setsid "$SUPERVISOR_BIN/supervisord" -c "$SUPERVISOR_CONF" &
pid=$!
trap 'kill -TERM "$pid" 2>/dev/null || true' INT TERM HUP
rc=0
while kill -0 "$pid" 2>/dev/null; do
  wait "$pid" && rc=0 || rc=$?  # a trapped signal interrupts the wait: keep waiting for the stop
done
if wait "$pid" 2>/dev/null; then rc=0; else r=$?; ((r == 127)) || rc=$r; fi
exit "$rc"
