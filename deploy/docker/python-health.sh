#!/usr/bin/env bash
# Purpose: health check of the Python services, the liveness contract: `python -m fgc_common.health`
# exits 0 while the service keeps touching $FGC_HEARTBEAT_FILE (broker connection up, main loop alive).
#
# usage: fgc-health [MAX_AGE=15]
set -euo pipefail
exec python -m fgc_common.health "${FGC_HEARTBEAT_FILE:?FGC_HEARTBEAT_FILE is not set}" --max-age "${1:-15}"
