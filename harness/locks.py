"""Run and dataset locks: an OS file lock (flock) held by the live process, so a holder that dies,
even by SIGKILL, frees it at once and no lock is ever stale.

The lock file records the holder (host and pid) for the message the second process prints. flock
is per host on most network filesystems: on a shared filesystem, give each machine its own runs
(the grid's backend schedules one job per run directory).
"""

from __future__ import annotations

import fcntl
import os
import time
from pathlib import Path

from harness.atomic import HOST
from harness.errors import HarnessError

# How long `acquire(wait=False)` retries before it gives up: a probe takes the lock for an instant,
# and a run starting in that instant must not skip its job for it.
PROBE_GRACE_SECONDS = 0.1


class Lock:
    """`with Lock(path):` holds `path` exclusively; `acquire(wait=False)` returns False when another
    live process holds it."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self._fd: int | None = None

    def acquire(self, wait: bool, poll_seconds: float = 1.0, on_wait=None) -> bool:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        announced, started = False, time.monotonic()
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if not wait and time.monotonic() - started < PROBE_GRACE_SECONDS:
                    time.sleep(0.01)  # perhaps only a probe (is_held_elsewhere), which lets go at once
                    continue
                if not wait:
                    os.close(fd)
                    return False
                if on_wait is not None and not announced:
                    on_wait(self.holder())
                    announced = True
                time.sleep(poll_seconds)
        os.ftruncate(fd, 0)
        os.write(fd, f"{HOST} {os.getpid()}\n".encode())
        self._fd = fd
        return True

    def holder(self) -> str:
        try:
            host, pid = self.path.read_text().split()
            return f"pid {pid} on {host}"
        except (OSError, ValueError):
            return "another process"

    def is_held_elsewhere(self) -> bool:
        """True while another live process holds the lock (probing does not keep it, and needs only
        read access: another user's runs on a shared filesystem can be probed). False where the lock
        file cannot be read at all."""
        if self._fd is not None:
            return False
        try:
            fd = os.open(self.path, os.O_RDONLY)
        except OSError:
            return False
        try:
            # Shared: it fails exactly when a holder has the lock (holders take it exclusively), and a
            # read-only descriptor may take it on every filesystem (NFS emulates flock by fcntl locks).
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        finally:
            os.close(fd)  # closing releases a probe's lock
        return False

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> Lock:
        if not self.acquire(wait=False):
            raise HarnessError(f"{self.path.parent} is in use by {self.holder()}")
        return self

    def __exit__(self, *exc) -> None:
        self.release()
