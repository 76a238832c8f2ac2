"""Hand freed heap memory back to the operating system.

A run allocates and frees large, short-lived buffers: the COO sort of a matrix
preallocation, MUMPS factors replaced by new ones, the element matrices of a refill.
glibc's allocator returns freed memory to the system only from the top of its heap, so
a freed buffer below a live one stays resident; the next large buffer that does not fit
into the hole grows the heap again.  Measured on the Rayleigh channel (198 k acoustic
unknowns, the suite's largest factorization): its peak resident memory was 2.19 GB after
the FEM study in the same process and 1.64 GB alone; with :func:`trim_heap` before each
factorization, after a matrix preallocation, after a factorization is freed and after
PETSc's garbage collection it is 1.71 GB and 1.62 GB.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import resource


@functools.cache
def _malloc_trim():
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name).malloc_trim if name else None
    except (OSError, AttributeError):   # not glibc (macOS, musl): nothing to do
        return None


def trim_heap() -> None:
    """Return the free pages of the heap to the system (glibc ``malloc_trim``; no-op elsewhere).

    Local (not collective); costs about a millisecond per GB of heap.
    """
    trim = _malloc_trim()
    if trim is not None:
        trim(0)


def resident_mb() -> tuple[float, float]:
    """Return ``(current, peak)`` resident memory in MB (Linux; current after a trim).

    Local (not collective).
    """
    trim_heap()
    try:
        with open("/proc/self/statm") as f:
            current = int(f.read().split()[1]) * resource.getpagesize() / 2**20
    except OSError:
        current = float("nan")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return current, peak
