"""Experiment defaults per PDE: the training presets and what a config's ``"auto"`` means.

A PDE brings its own (the class data ``ParametricPDE.presets`` and ``ParametricPDE.auto``, or
the ``presets=`` and ``auto=`` of :func:`sparsepolicy.register_pde`, kept as given in its
``PDEEntry``); the generic defaults here fill in the rest. So the environments know PDEs only,
and the experiments decide what a run of one is.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

from sparsepolicy.envs import PDEEntry

__all__ = ["GENERIC_AUTO", "GENERIC_PRESETS", "pde_auto", "pde_presets"]

# Presets. "smoke": seconds, for tests. "default": a laptop run that shows learning (the KS
# reproduction's budget: 4 agents x 4 seeds fit in 90 minutes on 2 cores). "paper": the
# authors' budget. "fast": the quickest good law measured, a trainer with its own budget (the
# agent's defaults): the shared L0 law by gradients through the solver (KS: docs/algorithms.md,
# "The fast preset"). A PDE's own presets are merged over these, preset by preset.
GENERIC_PRESETS: Mapping[str, Mapping[str, Any]] = MappingProxyType(
    {
        "smoke": {
            "episodes": 16,
            "warmup_episodes": 8,
            "num_envs": 8,
            "updates_per_episode": 10,
            "eval_every": 0,
            "eval_episodes": 2,
            "checkpoint_every": 8,
            "buffer_size": 20_000,
        },
        "default": {"episodes": 200, "warmup_episodes": 24, "num_envs": 8, "eval_every": 40},
        "fast": {"agent": "l0-local-apg"},
        "paper": {
            "episodes": 10_000,
            "warmup_episodes": 500,
            "num_envs": 8,
            "eval_every": 100,
            "checkpoint_every": 100,
        },
    }
)

#: What the config's ``"auto"`` values mean for a PDE that does not say: the learner bootstraps
#: through the time limit, pruning keeps the largest contributions, ``reproduce`` prunes to 5
#: terms per actuator, a shared law sees 3 sensors (5 on a 2-D grid: ``GENERIC_2D_WINDOW``)
#: (KS's measured choices: docs/results.md "Time limits", docs/few-term-laws.md).
GENERIC_AUTO: Mapping[str, Any] = MappingProxyType(
    {
        "time_limit": "bootstrap",
        "prune_selection": "contribution",
        "reproduce_prune_terms": 5,
        "local_window": 3,
    }
)


#: ``local_window`` of ``"auto"`` on a 2-D PDE that sets none: the own sensor and the four
#: nearest of a square lattice (3, 1-D's, would split that shell of four).
GENERIC_2D_WINDOW = 5


def pde_presets(entry: PDEEntry) -> dict[str, dict[str, Any]]:
    """The training presets of ``entry``'s PDE, preset name -> ``TrainConfig`` fields: the
    generic ones with the PDE's own merged over them, preset by preset (an external task has
    no generic ``fast``: that is gradients through the product's solver)."""
    merged = {name: dict(fields) for name, fields in GENERIC_PRESETS.items()}
    if entry.is_task:  # "fast" is gradients through the product's own solver
        del merged["fast"]
    for name, fields in entry.presets.items():
        merged[name] = {**merged.get(name, {}), **fields}
    return merged


def pde_auto(entry: PDEEntry) -> dict[str, Any]:
    """What ``"auto"`` config values mean for ``entry``'s PDE: ``time_limit``,
    ``prune_selection``, ``reproduce_prune_terms`` and ``local_window``, the PDE's own over
    :data:`GENERIC_AUTO`.

    Raises:
        ValueError: The PDE sets a key that is none of these (naming it).
    """
    unknown = set(entry.auto) - set(GENERIC_AUTO)
    if unknown:
        raise ValueError(
            f"PDE {entry.name!r}: unknown auto keys {sorted(unknown)}; "
            f"allowed: {sorted(GENERIC_AUTO)}"
        )
    generic = dict(GENERIC_AUTO)
    if entry.is_task:  # a task's layout says how wide a window is
        layout = entry.pde.layout
        if layout is not None:
            generic["local_window"] = len(layout.window_names)
    elif entry.pde.grid.ndim == 2:  # the own sensor and its 4 nearest: a whole shell of a lattice
        generic["local_window"] = GENERIC_2D_WINDOW
    return {**generic, **entry.auto}
