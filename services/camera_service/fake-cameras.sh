#!/usr/bin/env bash
# Purpose: start N Aravis fake GigE Vision cameras in the foreground (for `make run`'s process manager):
# camera i listens on 127.0.0.(i+1) with serial FGC-SIM-i; SIGTERM/SIGINT are forwarded to every camera,
# and the script exits as soon as any camera exits (so the process manager sees the failure).
#
# usage: fake-cameras.sh [N=4] [extra arv-fake-gv-camera options, e.g. -r 20]
set -u
n="${1:-4}"
shift || true
if ! [[ "$n" =~ ^[1-9][0-9]*$ ]] || (( n > 254 )); then
  echo "fake-cameras.sh: N must be 1..254, got '$n'" >&2
  exit 2
fi
bin="$(command -v arv-fake-gv-camera-0.8 || true)"
if [[ -z "$bin" ]]; then
  echo "fake-cameras.sh: arv-fake-gv-camera-0.8 not found (apt-get install aravis-tools)" >&2
  exit 127
fi

# The fake camera binds only to an address that exists on an interface (AravisProject/aravis #465).
for ((i = 1; i < n; i++)); do
  addr="127.0.0.$((i + 1))"
  if ! ip -4 addr show dev lo | grep -q "inet $addr/"; then
    if [[ "$(id -u)" == 0 ]]; then
      ip addr add "$addr/8" dev lo 2>/dev/null || true
    else
      echo "fake-cameras.sh: $addr is not on lo and we are not root: camera $i will fail" >&2
    fi
  fi
done

pids=()
stop() {
  trap - TERM INT
  for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
  wait 2>/dev/null
  exit 0
}
trap stop TERM INT

for ((i = 0; i < n; i++)); do
  addr="127.0.0.$((i + 1))"
  echo "fake-cameras.sh: camera $i serial FGC-SIM-$i on $addr" >&2
  "$bin" -i "$addr" -s "FGC-SIM-$i" "$@" &
  pids+=("$!")
done

# Exit when any camera exits, taking the others down with it.
wait -n
rc=$?
echo "fake-cameras.sh: a camera exited (status $rc); stopping the others" >&2
for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
wait 2>/dev/null
exit "$rc"
