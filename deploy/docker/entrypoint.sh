#!/usr/bin/env bash
# Purpose: entry point of the Python image; runs the service command it is given (compose sets one a
# service). For a scaled encoder-worker (FGC_INSTANCE_SLOTS set) it first takes an instance id:
# with host networking every replica has the host's hostname, the encoder's default instance id, so
# replicas would share one MQTT client id and session. Each replica instead holds an flock on the lowest
# free slot file in a volume the replicas share and becomes instance `w<slot>`. The lock is held by the
# service process itself (inherited fd 9) and released by the kernel when it dies, so a restarted
# container gets its slot back (and the persistent session with the frame events queued for it), and a
# recreated or scaled-up one reuses a free slot instead of leaving another session behind on the broker.
set -euo pipefail
slots="${FGC_INSTANCE_SLOTS:-}"
if [[ -n $slots && -z ${FGC_ENCODER_WORKER__INSTANCE:-} ]]; then
  mkdir -p "$slots"
  for ((slot = 1; slot <= ${FGC_INSTANCE_SLOTS_MAX:-32}; slot++)); do
    exec 9>"$slots/slot-$slot.lock"
    if flock -n 9; then
      export FGC_ENCODER_WORKER__INSTANCE="w$slot"
      echo "$$ $(date -u +%FT%TZ)" >&9
      echo "entrypoint: instance $FGC_ENCODER_WORKER__INSTANCE (slot lock $slots/slot-$slot.lock)" >&2
      break
    fi
    exec 9>&-
  done
  if [[ -z ${FGC_ENCODER_WORKER__INSTANCE:-} ]]; then
    echo "entrypoint: every instance slot in $slots is taken (FGC_INSTANCE_SLOTS_MAX=${FGC_INSTANCE_SLOTS_MAX:-32})" >&2
    exit 2
  fi
fi
exec "$@"
