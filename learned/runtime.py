"""Process-wide settings for the learned goal models' CPU inference, which the command-line
tools apply at start-up (nothing is changed on import).

`reuse_freed_memory`: glibc's malloc serves a block above its mmap threshold (128 KiB at
first) with fresh pages from the kernel and gives them back on free, and it trims the top of
its heap once more than a few such blocks lie free there. An adaptation allocates hundreds of
tensors of that size (a 32-bin hue histogram of a 64 px demo is 1.5 MiB), so each one
page-faults its memory in again, which costs more than the arithmetic on it: a sixth to a
fifth of the shipped MLMA-DAML++'s adapt + predict (23.4 against 19.8 ms median, one
thread, measured back to back). Raising both thresholds keeps
freed blocks in the heap for the next tensor; the process then holds on to its peak heap.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import sys

# mallopt's parameters (malloc.h).
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
# Blocks up to this size come from the heap; a 256 px paper-config batch's largest activation
# is below it.
MMAP_THRESHOLD_BYTES = 64 << 20
# Free memory above this at the top of the heap goes back to the kernel.
TRIM_THRESHOLD_BYTES = 256 << 20


@functools.cache
def reuse_freed_memory() -> bool:
    """Keeps freed tensor memory in glibc's heap for reuse (once per process). True when the
    settings took, False where the C library is not glibc (macOS, musl): there it is a no-op."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))
