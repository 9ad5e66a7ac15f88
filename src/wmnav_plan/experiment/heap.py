"""Giving the C heap's freed pages back to the system between episodes.

A process that runs episode after episode (an eval worker, the soak, a gymnasium loop) frees
each finished episode's arrays, grids and solvers, but glibc's malloc keeps the pages of free
chunks that lie between chunks still in use, and every episode's peak (a large house, a long
planning grid) leaves a higher high-water mark: in bench/soak.py the heap in use stayed at
~132 MB over 30 episodes while the arena grew from 161 MB to 222 MB of which up to 95 MB was
free, and the worker's RSS grew with it (+68 MB per 100 episodes). `malloc_trim(0)` hands those
free pages back (madvise on the inside of free chunks, not only the top of the heap), which kept
the same 30 episodes' RSS within 7 MB.

Only glibc has `malloc_trim`; elsewhere (macOS, musl, Windows) `release_freed_heap` does nothing
and says so.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import logging

log = logging.getLogger(__name__)


@functools.cache
def _malloc_trim():
    """glibc's malloc_trim, or None where the C library has none."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None)
    except OSError:
        return None
    fn = getattr(libc, "malloc_trim", None)
    if fn is None:
        log.debug("the C library has no malloc_trim: freed heap stays with the process")
        return None
    fn.argtypes = [ctypes.c_size_t]
    fn.restype = ctypes.c_int
    return fn


def release_freed_heap() -> bool:
    """Return the C heap's free pages to the system (glibc `malloc_trim(0)`); call it after an
    episode's objects are dropped. True when the library has the call (whether or not any
    memory was released), False where it has none."""
    fn = _malloc_trim()
    if fn is None:
        return False
    fn(0)
    return True
