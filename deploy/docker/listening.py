#!/opt/venv/bin/python
"""Health check of the motor simulator: a process of this container holds a listening TCP socket on PORT.

Connecting would not do: the simulator serves one client and a new one replaces the gateway. With host
networking /proc/net/tcp lists the whole host's sockets, so the socket's inode must also be one of the
open file descriptors of a process visible here (the container's own PID namespace).

usage: fgc-listening PORT
"""

import os
import sys
from pathlib import Path

LISTEN = "0A"


def listening_inodes(port: int) -> set[str]:
    inodes = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            local, state, inode = fields[1], fields[3], fields[9]
            if state == LISTEN and int(local.rsplit(":", 1)[1], 16) == port:
                inodes.add(inode)
    return inodes


def held_here(inodes: set[str]) -> bool:
    wanted = {f"socket:[{i}]" for i in inodes}
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
        except OSError:
            continue
        for fd in fds:
            try:
                if os.readlink(f"/proc/{pid}/fd/{fd}") in wanted:
                    return True
            except OSError:
                continue
    return False


def main() -> int:
    port = int(sys.argv[1])
    inodes = listening_inodes(port)
    if not inodes:
        print(f"nothing listens on TCP port {port}", file=sys.stderr)
        return 1
    if not held_here(inodes):
        print(f"TCP port {port} is held by a process outside this container", file=sys.stderr)
        return 1
    print(f"listening on TCP port {port}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
