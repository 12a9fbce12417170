"""A one-slot pipeline stage: a thread that runs one job at a time while its caller prepares the next.

The encoder-worker hands each encoded frame to it (writes, announcement, spool delete), so frame n+1
is encoded while frame n is written. `submit` waits while a job is in hand: at most one job runs and
none queue behind it, so the caller never gets more than one frame ahead, and jobs run in the order
given. `close` lets the job in hand finish, then joins the thread.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Generic, TypeVar

log = logging.getLogger("fgc.encoder_worker.stage")

Job = TypeVar("Job")


class Stage(Generic[Job]):
    def __init__(self, run: Callable[[Job], None], name: str):
        self._run_job = run  # must not raise: it handles its own errors (an escape is logged and dropped)
        self._name = name
        self._cond = threading.Condition()
        self._job: Job | None = None  # the job in hand, from submit until it has run
        self._closing = False
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name=self._name, daemon=True)
        self._thread.start()

    def submit(self, job: Job) -> None:
        """Hand over a job, waiting until the previous one has run. Raises RuntimeError after close()."""
        with self._cond:
            while self._job is not None and not self._closing:
                self._cond.wait()
            if self._closing:
                raise RuntimeError(f"{self._name} stage is closed")
            self._job = job
            self._cond.notify_all()

    def wait_idle(self, timeout: float | None = None) -> bool:
        """True once no job is in hand (False when the timeout came first)."""
        with self._cond:
            return self._cond.wait_for(lambda: self._job is None, timeout)

    @property
    def busy(self) -> bool:
        with self._cond:
            return self._job is not None

    def close(self, timeout: float) -> bool:
        """Let the job in hand finish and stop the thread; False if it is still running after timeout."""
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        if self._thread is None:
            return True
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def _loop(self) -> None:
        while True:
            with self._cond:
                while self._job is None and not self._closing:
                    self._cond.wait()
                job = self._job
                if job is None:  # closing with nothing in hand
                    return
            try:
                self._run_job(job)
            except Exception:  # the job's own handler failed: a bug, logged; the stage keeps going
                log.exception("%s: unexpected failure", self._name)
            with self._cond:
                self._job = None
                self._cond.notify_all()
