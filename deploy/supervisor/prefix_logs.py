"""supervisord event listener for `make run`: every program's output in one terminal, each line
prefixed with the program's name, as honcho showed it; supervisord's own log lines (spawned, exited,
gave up) prefixed "supervisord".

supervisord sends each chunk a program writes as a PROCESS_LOG event (stdout_events_enabled); this
listener cuts the chunks into lines and writes them to its stderr, which supervisord passes to its
own stdout, the terminal. supervisord's own log is read from its log file after every event, because
supervisord writes it there and nowhere else when `silent` is set. The protocol is supervisord's
event-listener protocol (READY, a header line with len, the payload, RESULT), spoken on the binary
streams: a payload's len counts bytes. The files in run/logs/ stay the complete record.
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

COLOURS = ("36", "33", "32", "35", "34", "96", "93", "92", "95", "94")


def parse_headers(line: bytes) -> dict[str, str]:
    return dict(token.split(":", 1) for token in line.decode("utf-8", "replace").split())


class Printer:
    def __init__(self, out, colour: bool, width: int = 14):
        self.out = out
        self.colour = colour
        self.width = width
        self.partial: dict[str, bytes] = {}
        self.colours: dict[str, str] = {}

    def prefix(self, name: str) -> bytes:
        label = name.ljust(self.width)
        if self.colour:
            code = self.colours.setdefault(name, COLOURS[len(self.colours) % len(COLOURS)])
            label = f"\x1b[{code}m{label}\x1b[0m"
        return f"{label} | ".encode()

    def feed(self, name: str, data: bytes) -> None:
        """Print the complete lines of data; keep a trailing partial line for the next chunk."""
        data = self.partial.pop(name, b"") + data
        *lines, rest = data.split(b"\n")
        if rest:
            self.partial[name] = rest
        if lines:
            head = self.prefix(name)
            self.out.write(b"".join(head + line.rstrip(b"\r") + b"\n" for line in lines))
            self.out.flush()

    def flush(self, name: str) -> None:
        rest = self.partial.pop(name, None)
        if rest:
            self.out.write(self.prefix(name) + rest + b"\n")
            self.out.flush()


class LogFollower:
    """The new bytes of supervisord's own log file, from `start` on (its size before this run)."""

    def __init__(self, path: Path, start: int):
        self.path = path
        self.offset = start
        self.inode: int | None = None

    def read(self) -> bytes:
        try:
            st = self.path.stat()
        except OSError:
            return b""
        if self.inode is not None and st.st_ino != self.inode:
            self.offset = 0  # rotated: the new file starts from its beginning
        if st.st_size < self.offset:
            self.offset = 0
        self.inode = st.st_ino
        with open(self.path, "rb") as f:
            f.seek(self.offset)
            data = f.read()
        self.offset += len(data)
        return data


def main() -> int:
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    printer = Printer(sys.stderr.buffer, colour=os.environ.get("FGC_LOG_COLOUR") == "1")
    run_dir = Path(os.environ.get("FGC_RUN_DIR", "run"))
    own = LogFollower(run_dir / "logs" / "supervisord.log", int(os.environ.get("FGC_SUPERVISOR_LOG_START", "0")))

    def show_own_log() -> None:
        printer.feed("supervisord", own.read())

    def last_words(*_) -> None:  # stopped last: show what supervisord logged about the others' stop
        show_own_log()
        printer.flush("supervisord")
        sys.exit(0)

    signal.signal(signal.SIGTERM, last_words)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is supervisord's to handle, not ours
    while True:
        stdout.write(b"READY\n")
        stdout.flush()
        line = stdin.readline()
        if not line:
            return 0
        headers = parse_headers(line)
        payload = stdin.read(int(headers["len"]))
        event = headers.get("eventname", "")
        if event.startswith("PROCESS_LOG"):
            head, _, data = payload.partition(b"\n")
            printer.feed(parse_headers(head)["processname"], data)
        elif event.startswith("PROCESS_STATE"):
            name = parse_headers(payload.partition(b"\n")[0]).get("processname")
            if name:
                printer.flush(name)
        show_own_log()
        stdout.write(b"RESULT 2\nOK")
        stdout.flush()


if __name__ == "__main__":
    sys.exit(main())
