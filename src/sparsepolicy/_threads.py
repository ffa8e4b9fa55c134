"""How many threads a command's torch operations use: one, unless the user asks for more.

torch runs its intra-op parallel regions on an OpenMP pool with one thread per core, and
OpenMP's threads spin while they wait for each other. On a machine with other work that
spinning takes the cores from the thread being waited for: measured with
``benchmarks/fair_share.py`` (2 cores, two busy processes beside it), ``evaluate`` of a KS run
took 6.3x its quiet wall time and 4.4x its quiet user CPU with torch's default of 2 threads,
and 1.6x and 1.0x with one thread, which is also as fast on the quiet machine (3.8 s against
3.6 s). So every command sets one thread unless ``--threads`` or ``OMP_NUM_THREADS`` says
otherwise, and a run records what it ran with (:func:`thread_settings`).

numpy's BLAS (OpenBLAS: the least squares of every fit) has a pool of its own, one thread
per core, whose threads spin the same way: ``identify --env ks2d-8x8`` beside two busy
processes took 1.26x its quiet user CPU with two BLAS threads and 1.05x with one
(``benchmarks/fair_share.py --commands identify-ks2d``). The same count therefore limits it.
"""

from __future__ import annotations

import os

import torch
from threadpoolctl import threadpool_info, threadpool_limits

__all__ = ["THREAD_VARIABLES", "resolve_threads", "set_threads", "thread_settings"]

#: The environment variables that set the thread pools of torch and the libraries under it.
THREAD_VARIABLES = (
    "OMP_NUM_THREADS",
    "OMP_WAIT_POLICY",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "NUMBA_NUM_THREADS",
)


def resolve_threads(threads: int | None) -> int:
    """The number of torch threads to use: ``threads`` if given, else ``OMP_NUM_THREADS`` if
    set, else 1.

    Raises:
        ValueError: ``threads`` or ``OMP_NUM_THREADS`` is not an integer >= 1.
    """
    if threads is None:
        text = os.environ.get("OMP_NUM_THREADS", "").strip()
        if not text:
            return 1
        try:
            threads = int(text)
        except ValueError:
            raise ValueError(f"OMP_NUM_THREADS must be an integer >= 1; got {text!r}") from None
        if threads < 1:
            raise ValueError(f"OMP_NUM_THREADS must be an integer >= 1; got {text!r}")
        return threads
    if int(threads) != threads or threads < 1:
        raise ValueError(f"--threads must be an integer >= 1; got {threads}")
    return int(threads)


def set_threads(threads: int | None) -> int:
    """Set torch's intra-op threads and numpy's BLAS threads to :func:`resolve_threads` of
    ``threads``; returns it."""
    n = resolve_threads(threads)
    torch.set_num_threads(n)
    threadpool_limits(n, user_api="blas")
    return n


def thread_settings() -> dict[str, int | str]:
    """What this process computes with: torch's intra-op threads, numpy's BLAS threads (the
    most of its BLAS libraries) and every variable of :data:`THREAD_VARIABLES` that is set
    (for a run's provenance)."""
    blas = [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]
    settings: dict[str, int | str] = {"torch_threads": torch.get_num_threads()}
    if blas:
        settings["blas_threads"] = max(blas)
    settings |= {name: os.environ[name] for name in THREAD_VARIABLES if name in os.environ}
    return settings
