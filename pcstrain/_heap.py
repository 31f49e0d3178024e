"""Giving freed memory back to the operating system between the stages of a run."""
from __future__ import annotations

import ctypes
import ctypes.util
import functools


@functools.cache
def _libc():
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
    except OSError:
        return None
    return libc if libc is not None and hasattr(libc, "malloc_trim") else None


def release_freed() -> None:
    """Return the heap's free pages to the system (glibc's ``malloc_trim``; elsewhere nothing).

    Arrays of a few MB come from the heap, and glibc keeps their pages after they are
    freed: a stage's arrays would otherwise still count in the process's peak under the
    next stage's (frame 0's DIC references under the output writers').
    """
    libc = _libc()
    if libc is not None:
        libc.malloc_trim(0)
