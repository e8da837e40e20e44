"""Keep freed memory in the process: glibc's malloc without mmap and without trimming, for training
and evaluation (the `malloc` key of conf/train.yaml and conf/eval.yaml).

By default glibc hands a freed block above its mmap threshold (which adapts, up to 32 MiB) back to
the system, and the heap's free top above a trim threshold too; the next train step allocates the
same sizes again and touches every page of them anew, one page fault per 4 KiB. On the 2-core CPU
the paper-scale step took 0.2-0.4 M minor faults a step (1.0-1.3 s of system time) and the
official code's 0.6-1.5 M. `python benchmarks/bench_malloc.py` (fresh processes in turn, each side
its own: glibc's defaults cannot be restored inside a process): paper step eager 0.71x, compiled
0.82x with keep (medians of 4 rounds), peak resident memory 6 % and 17 % higher; its evaluation
forward (`--eval`) 0.68x; the CPU demo's small tensors never leave the heap (no faults either way),
so it is unchanged. Freed memory is reused instead of returned, so a process stays at its peak,
which a training process reaches every step anyway.

Only glibc (Linux) has mallopt; `malloc: auto` leaves other systems' allocators as they are.
Where blocks sit in memory changes no value: the setting is result-neutral.
"""

from __future__ import annotations

import ctypes
import logging

from lara.config_checks import MALLOC_CHOICES, ConfigError  # conf/train.yaml's and conf/eval.yaml's `malloc`

log = logging.getLogger(__name__)

# glibc's malloc.h
M_TRIM_THRESHOLD = -1
M_MMAP_MAX = -4
TRIM_THRESHOLD = 2**31 - 1  # mallopt takes an int: free heap top up to 2 GiB stays in the process

_kept = False  # set once keep_freed_memory succeeded: glibc's adaptive defaults cannot be restored after it


class MallocUnavailable(RuntimeError):
    """This system's C library has no glibc mallopt."""


def keep_freed_memory() -> None:
    """Large blocks from the heap instead of mmap (M_MMAP_MAX = 0), and the heap's free top kept
    (M_TRIM_THRESHOLD), for the whole process and the processes it forks from now on."""
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError) as error:
        raise MallocUnavailable(f"this system has no glibc mallopt ({error})") from error
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    if mallopt(M_MMAP_MAX, 0) != 1 or mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD) != 1:
        raise MallocUnavailable(f"glibc's mallopt refused M_MMAP_MAX = 0 or M_TRIM_THRESHOLD = {TRIM_THRESHOLD}")
    global _kept
    _kept = True


def apply_malloc(choice: str) -> str:
    """Apply conf/train.yaml's (or conf/eval.yaml's) `malloc` and return what the process now runs: "keep" or "system".

    keep: as keep_freed_memory, refused with the reason where it cannot be; auto: the same where
    glibc has it, else the system's allocator as it is; system: nothing changed, which in a process
    that kept freed memory before (a reused sweep worker) is still "keep", and says so."""
    if choice not in MALLOC_CHOICES:
        raise ConfigError(f"malloc={choice!r}: must be one of {', '.join(MALLOC_CHOICES)}")
    if choice == "system":
        if _kept:
            log.warning("malloc=system: this process already keeps freed memory (an earlier malloc=keep or auto in it); "
                        "glibc's defaults cannot be restored inside a process, so it goes on as keep")
            return "keep"
        return "system"
    try:
        keep_freed_memory()
    except MallocUnavailable as error:
        if choice == "keep":
            raise ConfigError(f"malloc=keep: {error}; malloc=auto or malloc=system runs with this system's allocator") from error
        log.info("malloc=auto: %s; the system's allocator is left as it is", error)
        return "system"
    log.info("malloc=%s: glibc's malloc keeps freed memory in this process (lara.training.malloc)", choice)
    return "keep"
