"""Test-wide settings: one torch thread (2-core CI machines; oversubscription is 10x slower)."""

import sys
from pathlib import Path

from sparsepolicy._threads import set_threads

set_threads(1)

# The external tasks' modules are imported by name, here and in the worker processes they start
# (which take this path): the tests' own (task_envs) and the examples' (pendulum_task, ...).
ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests"), str(ROOT / "examples")]
