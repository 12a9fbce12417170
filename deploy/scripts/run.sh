#!/usr/bin/env bash
# `make run`: the whole rig as local processes under supervisord (deploy/supervisor/supervisord.conf).
# A process that dies is restarted (with backoff, up to a limit) while the others keep running; every
# program's output shows here prefixed with its name and is kept in run/logs/<program>.log; Ctrl-C or
# SIGTERM stops the services first and the broker last, then exits 0.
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
export PYTHONUNBUFFERED=1  # each log line reaches the terminal when it is written
# the listener shows supervisord's own log from here on, not the previous runs' lines
FGC_SUPERVISOR_LOG_START=$(stat -c %s "$FGC_RUN_DIR/logs/supervisord.log" 2>/dev/null || echo 0)
export FGC_SUPERVISOR_LOG_START
if [[ -t 1 ]]; then export FGC_LOG_COLOUR=1; fi
exec "$SUPERVISOR_BIN/supervisord" -c "$SUPERVISOR_CONF"
