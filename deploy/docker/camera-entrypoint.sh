#!/usr/bin/env bash
# Purpose: start the camera-service from the mounted rig TOML. In the sim profile FGC_SIM_CAMERA_NET moves
# the fake cameras' loopback addresses: every `device_id = "127.0.0.N"` of the config becomes NET.N in a
# copy under /run/fgc, so a second simulation (make test-compose) can run beside `make run` without
# touching the TOML. A rig's cameras (real addresses or serial numbers) are left as they are.
set -euo pipefail
config="${FGC_CONFIG:-/etc/fgc/fgc.toml}"
net="${FGC_SIM_CAMERA_NET:-}"
if [[ -n $net && $net != 127.0.0 ]]; then
  if ! [[ $net =~ ^127\.[0-9]{1,3}\.[0-9]{1,3}$ ]]; then
    echo "camera-entrypoint: FGC_SIM_CAMERA_NET must be 127.X.Y, got '$net'" >&2
    exit 2
  fi
  moved=/run/fgc/camera-service.toml
  sed -E "s/^([[:space:]]*device_id[[:space:]]*=[[:space:]]*\")127\.0\.0\.([0-9]{1,3})\"/\1${net}.\2\"/" \
    "$config" >"$moved"
  echo "camera-entrypoint: fake cameras on $net.N: $(grep -cE "device_id[[:space:]]*=[[:space:]]*\"${net//./\\.}\." "$moved") device_id(s) moved" >&2
  export FGC_CONFIG="$moved"
fi
exec fgc-camera-service "$@"
