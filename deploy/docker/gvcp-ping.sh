#!/usr/bin/env bash
# Purpose: health check of a GigE Vision device: it answers a GVCP DISCOVERY_CMD sent by unicast to
# ADDRESS:3956 with a DISCOVERY_ACK within a second (the same probe tests/harness/fake_cameras.py uses).
# Pure bash (/dev/udp) and coreutils, so the fake-camera image needs no Python.
#
# usage: gvcp-ping.sh [ADDRESS]   (default $FGC_CAMERA_ADDRESS)
set -euo pipefail
addr="${1:-${FGC_CAMERA_ADDRESS:?no address given}}"
exec 3<>"/dev/udp/$addr/3956"
# header: key 0x42, flags 0x11 (ack required), command 0x0002 DISCOVERY_CMD, length 0, request id 1
printf '\x42\x11\x00\x02\x00\x00\x00\x01' >&3
reply=$(timeout 1 head -c 4 <&3 2>/dev/null | od -An -tx1 | tr -d ' \n' || true)
# answer: status 0x0000, then acknowledge 0x0003 DISCOVERY_ACK
if [[ $reply != 00000003 ]]; then
  echo "no GVCP discovery answer from $addr:3956 (got '${reply}')" >&2
  exit 1
fi
echo "GVCP device answers on $addr"
