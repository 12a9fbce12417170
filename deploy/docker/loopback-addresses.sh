#!/usr/bin/env bash
# Purpose: the sim profile's one-shot init: put the fake cameras' addresses NET.1 .. NET.N on the host's
# loopback (host networking), because Aravis' fake camera binds only to an address that exists on an
# interface (AravisProject/aravis #465). Needs CAP_NET_ADMIN, which only this container gets.
# An address already present is fine (make run and the tests add the same kind).
#
# usage: loopback-addresses.sh NET N     e.g. loopback-addresses.sh 127.0.0 4
set -euo pipefail
net="${1:?usage: loopback-addresses.sh NET N}"
n="${2:-4}"
if ! [[ $net =~ ^127\.[0-9]{1,3}\.[0-9]{1,3}$ ]]; then
  echo "loopback-addresses: NET must be 127.X.Y (loopback only), got '$net'" >&2
  exit 2
fi
on_lo() { [[ $(ip -4 addr show dev lo) == *"inet $1/"* ]]; }
for ((i = 1; i <= n; i++)); do
  addr="$net.$i"
  if ! on_lo "$addr"; then
    ip addr add "$addr/8" dev lo 2>/dev/null || true # a concurrent add of the same address is fine
  fi
  if ! on_lo "$addr"; then
    echo "loopback-addresses: cannot add $addr to lo (is CAP_NET_ADMIN granted?)" >&2
    exit 1
  fi
  echo "loopback-addresses: $addr on lo"
done
