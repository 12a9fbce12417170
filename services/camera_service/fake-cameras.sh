#!/usr/bin/env bash
# Purpose: start N Aravis fake GigE Vision cameras in the foreground (for `make run`'s process manager):
# camera i listens on 127.0.0.(i+1) with serial FGC-SIM-i; SIGTERM/SIGINT are forwarded to every camera,
# and the script exits when its cameras have exited (status of the last one). A camera that dies alone
# is reported here and shows as offline in fgc/<rig>/camera/<label>/status; the others keep running.
# Without root, addresses missing on lo cannot be added: those cameras are skipped with a warning.
# FGC_FAKE_CAMERA_FIRST=127.0.N.M moves camera i to 127.0.N.(M+i) (tests keep off make run's addresses).
# Each camera dies with this script, even when it is SIGKILLed (setpriv --pdeathsig), so a restarted
# script never finds its old cameras still bound to the addresses.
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
have_addr() { ip -4 addr show dev lo | grep -q "inet $1/"; }

first="${FGC_FAKE_CAMERA_FIRST:-127.0.0.1}"
pids=()
# shellcheck disable=SC2329  # called by the trap below
stop() {
  trap - TERM INT
  for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
  wait 2>/dev/null
  exit 0
}
trap stop TERM INT

for ((i = 0; i < n; i++)); do
  addr="${first%.*}.$((${first##*.} + i))"
  if ! have_addr "$addr"; then
    if [[ "$(id -u)" == 0 ]]; then
      ip addr add "$addr/8" dev lo 2>/dev/null || true  # "exists" races are fine
    fi
    if ! have_addr "$addr"; then
      echo "fake-cameras.sh: $addr is not on lo (needs root: ip addr add $addr/8 dev lo); camera $i skipped" >&2
      continue
    fi
  fi
  echo "fake-cameras.sh: camera $i serial FGC-SIM-$i on $addr" >&2
  setpriv --pdeathsig KILL "$bin" -i "$addr" -s "FGC-SIM-$i" "$@" &
  pids+=("$!")
done
if (( ${#pids[@]} == 0 )); then
  echo "fake-cameras.sh: no camera could start" >&2
  exit 1
fi

rc=0
left=${#pids[@]}
while (( left > 0 )); do
  wait -n
  rc=$?
  left=0
  for p in "${pids[@]}"; do kill -0 "$p" 2>/dev/null && left=$((left + 1)); done
  echo "fake-cameras.sh: a camera exited (status $rc); $left still running" >&2
done
exit "$rc"
