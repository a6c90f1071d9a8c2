"""The C allocator's setting for training: a freed tensor's memory is kept for the next one.

PyTorch's CPU tensors come from the C library's ``malloc``. glibc serves a block
above its *mmap threshold* (128 KiB at first, raised as such blocks are freed, up to
32 MiB) by a fresh ``mmap`` and gives it back to the kernel when it is freed, and it
gives the heap's free top back above its *trim threshold*. The next tensor of that
size then faults its pages in again, each zeroed by the kernel. An update allocates and
frees the same activations and gradients at every step, so at large populations the
kernel's page faults are a large share of it (``benchmarks/update_speed.py``; the
figures in ``docs/population.md``).

:func:`keep_freed_memory` sets the mmap threshold to glibc's largest (32 MiB) and the
trim threshold to 1 GiB: blocks up to 32 MiB come from the heap, and freed ones stay
there for the next update. Nothing computed changes (the same arithmetic on memory from
elsewhere); the process keeps the memory of its largest step. It is the process's
setting, made once, by the run loop (:class:`.run_loop.RunLoop`) and the benchmarks. With
a C library other than glibc (macOS, musl) it does nothing.
"""

from __future__ import annotations

import ctypes
import platform

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # mallopt's parameters (glibc's malloc.h)
MMAP_THRESHOLD = 32 << 20  # the largest glibc accepts on a 64-bit machine
TRIM_THRESHOLD = 1 << 30

_set: bool | None = None  # whether they are set (None: not tried yet in this process)


def keep_freed_memory() -> bool:
    """Set glibc's thresholds (module docstring), once per process; whether they are set."""
    global _set
    if _set is None:
        mallopt = ctypes.CDLL(None).mallopt if platform.libc_ver()[0] == "glibc" else None
        _set = mallopt is not None and bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(
            mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    return _set
