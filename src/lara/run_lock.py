"""One writer per run dir: an OS lock that the run holds for its whole life.

`hold_run_dir(dir)` takes an exclusive `flock` on `<dir>/run.lock`. The kernel drops the lock
when its holder ends, however it ends (SIGKILL, a node's crash frees it on the file server), so a
killed run never leaves a stale lock behind and a requeued job or a re-run sweep point gets the
dir as soon as the old process is gone. A second process that finds the lock taken is refused at
once, naming the dir and the holder's PID and host (written into the file by the holder).

It imports neither torch nor Lightning. Network file systems: NFSv4 and most cluster file
systems implement flock across machines (Lustre needs its `flock` mount option); where a file
system does not, flock succeeds everywhere and only same-machine collisions are caught.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from contextlib import contextmanager
from pathlib import Path

from hydra.errors import CompactHydraException

LOCK_NAME = "run.lock"


class RunDirBusy(RuntimeError, CompactHydraException):
    """Another live process holds the run dir (Hydra prints the message without a traceback)."""


def _holder(fd: int) -> str:
    """Who holds the lock, from what it wrote into the file."""
    try:
        data = json.loads(os.pread(fd, 4096, 0).decode() or "null")
        return f"pid {data['pid']} on {data['host']}, since {data['started']}"
    except (ValueError, TypeError, KeyError, OSError):
        return "a process that is just starting (it has not written its pid yet)"


def acquire(run_dir: Path) -> int:
    """Take the run dir's lock; returns the open file descriptor that holds it (close it to release)."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = _holder(fd)
        os.close(fd)
        raise RunDirBusy(
            f"{run_dir} is in use by another run ({holder}; lock {path}). Two processes cannot write one run "
            "dir: wait for it to end (a re-run then continues or skips it), or choose another hydra.run.dir."
        ) from None
    except BaseException:
        os.close(fd)
        raise
    stamp = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.strftime("%Y-%m-%d %H:%M:%S")}
    os.ftruncate(fd, 0)
    os.pwrite(fd, json.dumps(stamp).encode(), 0)
    return fd


@contextmanager
def hold_run_dir(run_dir: Path, *, enabled: bool = True):
    """Hold the run dir's lock while the block runs (`enabled=False`: a no-op, for DDP ranks > 0,
    which share the dir of rank 0)."""
    if not enabled:
        yield
        return
    fd = acquire(run_dir)
    try:
        yield
    finally:
        os.close(fd)  # releases the flock; the file stays (removing it could race a new holder)
