"""Large tensors without page faults: glibc's heap keeps the blocks a training step frees.

Why: a training step allocates and frees the same few large tensors every step (a batch of
64 camera frames as float is 9.4 MB). glibc serves a block above its mmap threshold with a
fresh ``mmap`` and gives it back on free, so every step the kernel zero-fills those pages
again: in ``dexhand train`` on the toy vision dataset the image normalisation alone took
3.35 ms of a 7-8 ms ``data_s`` (0.72 ms with the blocks kept; its arithmetic is 0.5 ms),
which made the loader look like the bottleneck (benchmarks/bench_learning_loop.py).

What: :func:`keep_freed_blocks` raises the mmap threshold to glibc's maximum (32 MiB on
64-bit) and stops the heap trimming back to the OS, as ``MALLOC_MMAP_THRESHOLD_`` and
``MALLOC_TRIM_THRESHOLD_`` would at start-up. The process's peak memory is unchanged (freed
blocks are reused, not added). Elsewhere than glibc it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import platform

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
MMAP_THRESHOLD = 32 * 1024 * 1024  # glibc's HEAP_MAX_SIZE / 2 on 64-bit: the most it takes
TRIM_THRESHOLD = 2**31 - 1  # the largest an int takes: never trim


def keep_freed_blocks() -> bool:
    """Make glibc keep large freed blocks for reuse; True when it took both settings."""
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    mallopt = libc.mallopt
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    mmap_ok = mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
    trim_ok = mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
    return mmap_ok and trim_ok
