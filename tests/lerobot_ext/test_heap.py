"""glibc keeps a training step's large freed tensors: no fresh mmap, no page faults, for them."""

from __future__ import annotations

import ctypes
import platform
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(
    platform.libc_ver()[0] != "glibc" or not hasattr(ctypes.CDLL(None), "mallinfo2"),
    reason="a glibc (>= 2.33) setting",
)

# A 16 MB block (a batch of 64 float frames of 96x128 is 9.4 MB), allocated and freed: whether
# glibc served it from a fresh mmap (mallinfo2's hblks) and what the heap kept after the free.
_BLOCK = """
import ctypes, sys
from dexhand.lerobot_ext import heap
names = ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks",
         "fordblks", "keepcost")
class Info(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in names]
libc = ctypes.CDLL(None)
libc.mallinfo2.restype = Info
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
libc.free.argtypes = [ctypes.c_void_p]
if sys.argv[1] == "keep":
    assert heap.keep_freed_blocks()
before = libc.mallinfo2()
block = libc.malloc(16 << 20)
held = libc.mallinfo2()
libc.free(block)
after = libc.mallinfo2()
print(held.hblks - before.hblks, (after.arena - before.arena) >> 20)
"""
# A step as a training step makes them: four 9.4 MB tensors alive at once, then freed; the
# minor page faults of 20 such steps after warm-up.
_FAULTS = """
import resource, sys, torch
from dexhand.lerobot_ext import heap
assert heap.keep_freed_blocks()
frames = torch.zeros(64, 3, 96, 128, dtype=torch.uint8)
def step():
    a = frames.float(); b = a / 255.0; c = b - 0.5; d = c * 2.0
    return float(d[0, 0, 0, 0])
for _ in range(5):
    step()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    step()
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""
PAGES = 64 * 3 * 96 * 128 * 4 // 4096  # one float batch: 2304 pages


def _run(code: str, *args: str) -> list[int]:
    run = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    return [int(v) for v in run.stdout.split()]


def test_a_freed_large_block_stays_in_the_heap_instead_of_a_fresh_mmap():
    assert _run(_BLOCK, "default") == [1, 0]  # glibc's default: its own mmap, unmapped on free
    mmapped, kept_mb = _run(_BLOCK, "keep")
    assert mmapped == 0 and kept_mb >= 16  # from the heap, and the heap keeps it


def test_training_steps_reuse_their_freed_tensors_without_page_faults():
    # measured 0-4608 with the setting; by default 183680 in most processes (20 steps of four
    # tensors faulted in again), 4576 in those where glibc's own threshold happens to adapt
    assert _run(_FAULTS)[0] < 3 * PAGES
