"""Every command keeps freed memory for reuse (glibc): a freed block stays in the heap."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

import sparsepolicy._memory
from sparsepolicy._memory import _glibc, allocator_settings
from sparsepolicy.cli import main

pytestmark = pytest.mark.skipif(_glibc() is None, reason="the allocator is tuned on glibc only")

#: Allocates and frees 8 MB (a training step's features), then prints how many more bytes the
#: heap holds free than before (glibc's mallinfo2 ``fordblks``). The module is loaded from its
#: file alone: importing the package (torch, numba) would move glibc's dynamic threshold first.
FREED = """
import ctypes, importlib.util, sys
spec = importlib.util.spec_from_file_location("memory", sys.argv[2])
memory = importlib.util.module_from_spec(spec)
spec.loader.exec_module(memory)
class Info(ctypes.Structure):
    names = "arena ordblks smblks hblks hblkhd usmblks fsmblks uordblks fordblks keepcost"
    _fields_ = [(name, ctypes.c_size_t) for name in names.split()]
libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = Info
if sys.argv[1] == "kept":
    assert memory.keep_freed_memory()
before = libc.mallinfo2().fordblks
block = bytearray(8 << 20)
del block
print(libc.mallinfo2().fordblks - before)
"""


def free_bytes_after_a_freed_block(setting: str) -> int:
    module = Path(sparsepolicy._memory.__file__)
    out = subprocess.run(
        [sys.executable, "-c", FREED, setting, str(module)],
        capture_output=True,
        text=True,
        check=True,
    )
    return int(out.stdout)


def test_a_freed_block_stays_for_reuse_only_where_the_memory_is_kept():
    assert free_bytes_after_a_freed_block("default") < 8 << 20  # handed back to the OS
    assert free_bytes_after_a_freed_block("kept") >= 8 << 20


def test_a_command_keeps_freed_memory_and_a_run_records_it(tmp_path):
    out = tmp_path / "run"
    argv = ["train", "--env", "cdr", "--preset", "smoke", "--episodes", "8", "--quiet"]
    assert main([*argv, "--out", str(out)]) == 0
    created = json.loads((out / "provenance.json").read_text())["created"]
    assert created["allocator"] == allocator_settings()
    assert created["allocator"]["allocator"] == "glibc, freed memory kept"
    assert created["allocator"]["trim_threshold"] == 1 << 30
