"""What this CPU offers the matmuls: whether bf16 pays here.

bf16 products are only fast with hardware that multiplies bf16 natively: AMX tiles (Intel Xeon
since Sapphire Rapids), where a 256-wide bf16 matmul runs several times faster than fp32. On
a CPU without it torch emulates them, and they are slower than fp32 (measured with
``benchmarks/update_throughput.py`` on an AVX2 EPYC: a TD3 update 6x slower). So ``"auto"``
means bf16 with AMX and fp32 without.
"""

from __future__ import annotations

import functools
from pathlib import Path

import torch

__all__ = [
    "PRECISIONS",
    "amx_available",
    "auto_precision",
    "cpu_description",
    "resolve_precision",
]

#: Values of a matmul-precision setting.
PRECISIONS = ("auto", "float32", "bfloat16")


@functools.cache
def amx_available() -> bool:
    """Whether torch can use AMX bf16 tiles on this CPU (asked of torch, which also requests
    the kernel's permission to use them; the Linux CPU flags where torch cannot say)."""
    init_amx = getattr(getattr(torch._C, "_cpu", None), "_init_amx", None)
    if init_amx is not None:
        return bool(init_amx())
    cpuinfo = Path("/proc/cpuinfo")  # pragma: no cover - torch builds without the query
    return cpuinfo.is_file() and "amx_bf16" in cpuinfo.read_text().split()


def resolve_precision(precision: str) -> str:
    """``"float32"`` or ``"bfloat16"``: ``precision`` itself, or for ``"auto"`` bf16 exactly
    where :func:`amx_available`.

    Raises:
        ValueError: ``precision`` is not one of :data:`PRECISIONS`.
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {list(PRECISIONS)}; got {precision!r}")
    if precision == "auto":
        return auto_precision(cpu_description())
    return precision


def cpu_description() -> str:
    """torch's vector instruction set on this CPU, and ``+AMX`` where bf16 tiles are usable."""
    return torch.backends.cpu.get_cpu_capability() + ("+AMX" if amx_available() else "")


def auto_precision(cpu: str) -> str:
    """What ``"auto"`` resolves to on the CPU that ``cpu`` (a :func:`cpu_description`, e.g. a
    run's provenance) describes: ``"bfloat16"`` with AMX, ``"float32"`` without."""
    return "bfloat16" if cpu.endswith("+AMX") else "float32"
