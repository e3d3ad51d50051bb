"""Giving freed heap memory back to the operating system.

glibc keeps memory freed by a process in its heap arenas for reuse, and raises its mmap threshold
after each large free, so that later large blocks come from the heap too. A node that allocates
and frees big temporaries every cycle (the mapper: a render, gradients and copies of its local
map each second; the local planner: a collision index and grid per local map) then holds more
resident memory the longer it runs, although what it keeps
is bounded. ``malloc_trim(0)`` returns the free pages of every arena. Measured on the soak's
poses replayed into the mapper (160×120, 3 iterations, 185k Gaussians): resident memory 650 →
681 MB over a second pass without it, 593 → 593 MB with it after each update.
"""
from __future__ import annotations

import ctypes
import ctypes.util
from functools import lru_cache
from typing import Any


@lru_cache(maxsize=1)
def _libc() -> Any:
    name = ctypes.util.find_library("c")
    try:
        lib = ctypes.CDLL(name) if name else None
    except OSError:
        return None
    return lib if lib is not None and hasattr(lib, "malloc_trim") else None


def release_free_memory() -> bool:
    """Return the heap's free pages to the OS (glibc); False where there is no ``malloc_trim``."""
    lib = _libc()
    if lib is None:
        return False
    lib.malloc_trim(0)
    return True
