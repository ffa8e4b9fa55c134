"""Why every command keeps freed memory for reuse instead of handing it back to the OS.

glibc's malloc serves a block of over 128 KiB (a threshold that grows, up to 32 MiB, with the
blocks freed) from fresh pages of its own, and gives the top of its heap back to the OS once
more than twice that lies free there. A training step's large tensors (a shared law's
windows on 64 jets: batch 256 x 64 rows of features, several MB each) are allocated and freed
every step, so each step faults every page of them in again: measured with
``benchmarks/allocator.py`` (2-core AMD EPYC, one torch thread), a TD3 update of
``l0-local-td3`` on ``ks2d-8x8`` with the law's features formed took 3.4x as long as with the
freed memory kept (75 ms against 22 ms); with the law contracted as a tensor, 1.6x. So the
commands keep up to
:data:`TRIM_THRESHOLD` free at the heap's top and serve blocks under :data:`MMAP_THRESHOLD`
from the heap; a process holds on to its peak instead of returning it between steps.

Other C libraries (macOS, musl) are left as they are; :func:`allocator_settings` says what a
process runs with, for a run's provenance.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

__all__ = ["MMAP_THRESHOLD", "TRIM_THRESHOLD", "allocator_settings", "keep_freed_memory"]

#: Free bytes glibc keeps at the top of its heap before returning them (``M_TRIM_THRESHOLD``).
TRIM_THRESHOLD = 1 << 30
#: Blocks at least this large get pages of their own (``M_MMAP_THRESHOLD``; glibc's maximum).
MMAP_THRESHOLD = 32 << 20
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3

_applied: dict[str, int] = {}


@functools.cache
def _glibc() -> ctypes.CDLL | None:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.gnu_get_libc_version  # noqa: B018 (raises AttributeError off glibc)
    except (OSError, AttributeError):
        return None
    return libc


def keep_freed_memory() -> bool:
    """Set glibc's trim and mmap thresholds of this process (see the module's docstring).

    Returns:
        Whether they were set: ``False`` off glibc, or where glibc refused a value.
    """
    libc = _glibc()
    if libc is None:
        return False
    done = libc.mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
    done = libc.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1 and done
    if done:
        _applied.update(trim_threshold=TRIM_THRESHOLD, mmap_threshold=MMAP_THRESHOLD)
    return done


def allocator_settings() -> dict[str, int | str]:
    """What this process allocates with: the thresholds set by :func:`keep_freed_memory`, or
    ``{"allocator": "default"}``."""
    return (
        {"allocator": "glibc, freed memory kept", **_applied}
        if _applied
        else {"allocator": "default"}
    )
