#!/usr/bin/env bash
# Purpose: health check for the camera-service (no Python in its image): healthy while the service keeps
# touching $FGC_HEARTBEAT_FILE, which it does only with its broker connection up and its loop alive
# (the liveness contract in docs/deploy.md); stale for more than MAX_AGE seconds = unhealthy.
#
# usage: heartbeat-fresh.sh [MAX_AGE=15]
set -euo pipefail
max_age="${1:-15}"
file="${FGC_HEARTBEAT_FILE:?FGC_HEARTBEAT_FILE is not set}"
if [[ ! -f $file ]]; then
  echo "no heartbeat yet: $file does not exist" >&2
  exit 1
fi
age=$(($(date +%s) - $(stat -c %Y "$file")))
if ((age > max_age)); then
  echo "heartbeat $file is ${age} s old (more than ${max_age} s)" >&2
  exit 1
fi
echo "heartbeat ${age} s old"
