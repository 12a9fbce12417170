#!/usr/bin/env bash
# supervisorctl for the rig `make run` started: `deploy/scripts/ctl.sh status`, `... restart services:scheduler`,
# `... tail -f simulators:motor_sim`. `make status` is the first of these.
set -euo pipefail
cd "$(dirname "$0")/../.."
source deploy/scripts/supervisor-env.sh
exec "$SUPERVISOR_BIN/supervisorctl" -c "$SUPERVISOR_CONF" "$@"
