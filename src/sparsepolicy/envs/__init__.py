"""Parametric PDE control environments (gymnasium), their solvers and parameter spaces.

Importing :mod:`sparsepolicy` registers the built-in PDEs (:mod:`sparsepolicy.envs.registry`)

- ``ks``: ``sparsepolicy/KuramotoSivashinsky-v0`` (1000 control steps, the paper's),
- ``ks-44``, ``ks-88``, ``ks-176``, ``ks-352``: ``sparsepolicy/KuramotoSivashinsky-L44-v0``,
  ``-L88-v0``, ``-L176-v0`` and ``-L352-v0`` (KS on 2, 4, 8 and 16 times the domain at the
  paper's spacing, with 16, 32, 64 and 128 actuators),
- ``cdr``: ``sparsepolicy/ConvectionDiffusionReaction-v0`` (50 control steps, the paper's),
- ``burgers``: ``sparsepolicy/Burgers-v0`` (forced viscous Burgers, 200 control steps),
- ``allen-cahn``: ``sparsepolicy/AllenCahn-v0`` (200 control steps),
- ``fisher-kpp``: ``sparsepolicy/FisherKPP-v0`` (200 control steps),
- ``kdv``: ``sparsepolicy/KortewegDeVries-v0`` (100 control steps),
- ``ks2d``: ``sparsepolicy/KuramotoSivashinsky2D-v0`` (2-D KS, 4 x 4 jets, 250 control steps),
- ``kolmogorov``: ``sparsepolicy/KolmogorovFlow-v0`` (2-D Navier-Stokes, 4 x 4 torques, 250
  control steps),
- ``ks2d-8x8``, ``kolmogorov-8x8``: ``...-8x8-v0``, the same on an 8 x 8 lattice,
- ``ks2d-16x16``: ``sparsepolicy/KuramotoSivashinsky2D-16x16-v0``, 2-D KS on twice the side
  (``L = 44``, 64 x 64 points) with 16 x 16 jets at the 8 x 8 lattice's spacing and resolution,
- ``kolmogorov-hydrogym``, ``kolmogorov-hydrogym-modal``:
  ``sparsepolicy/KolmogorovFlow-HydroGym-v0`` and ``...-HydroGym-Modal-v0``, Kolmogorov flow
  on HydroGym's configuration (64 x 64, ``n = 4``, its ``Re = 200``, our 2500) with 8 x 8
  torques, or with HydroGym's four modal forces ``sin(k y)``, ``k = 4..7``,

each with a natively batched ``vector_entry_point`` used by :func:`make_vec`; a user's PDE
registers through the same :func:`register_pde`.
"""

from __future__ import annotations

import functools
from typing import Any

from sparsepolicy.envs.allen_cahn import ALLEN_CAHN_PARAMETERS, AllenCahn
from sparsepolicy.envs.burgers import BURGERS_PARAMETERS, Burgers
from sparsepolicy.envs.cache import TRANSIENT_CACHE, TransientCache
from sparsepolicy.envs.cdr import CDR_PARAMETERS, ConvectionDiffusionReaction
from sparsepolicy.envs.chaos import Chaos, leading_lyapunov_exponent
from sparsepolicy.envs.checks import check_pde, definition_failures, require_valid_definition
from sparsepolicy.envs.controllability import LinearModes, linear_modes, step_jacobian
from sparsepolicy.envs.core import BatchedControl
from sparsepolicy.envs.differentiable import (
    ControlState,
    DifferentiableControl,
    ParameterTerms,
    StepResult,
)
from sparsepolicy.envs.env import ParametricPDEEnv, build_control, check_device
from sparsepolicy.envs.equivariance import LayoutSymmetry, layout_symmetries
from sparsepolicy.envs.errors import PDEBlowUp, PDECheckError, PDEDefinitionError
from sparsepolicy.envs.fisher_kpp import FISHER_KPP_PARAMETERS, FisherKPP
from sparsepolicy.envs.grid import (
    PeriodicGrid,
    PeriodicGrid2D,
    collocated_layout,
    gaussian_actuators,
    lattice_layout,
)
from sparsepolicy.envs.identified import FieldTerm, IdentifiedPDE, field_library
from sparsepolicy.envs.kdv import KDV_PARAMETERS, KortewegDeVries
from sparsepolicy.envs.kolmogorov import (
    HYDROGYM_KOLMOGOROV_PARAMETERS,
    KOLMOGOROV_PARAMETERS,
    KolmogorovFlow,
    reynolds_from_hydrogym,
)
from sparsepolicy.envs.ks import KS_PARAMETERS, KuramotoSivashinsky
from sparsepolicy.envs.ks2d import KuramotoSivashinsky2D
from sparsepolicy.envs.parameters import ParameterSpace
from sparsepolicy.envs.pde import ParametricPDE, Timeline
from sparsepolicy.envs.registry import (
    PDEEntry,
    ensure_registered,
    entry_for_id,
    is_registered,
    pde_entry,
    register_pde,
    register_resolver,
    registered_pdes,
)
from sparsepolicy.envs.solvers import CNAB2, ETDRK4, SOLVERS, ExactLinear, Solver
from sparsepolicy.envs.symmetry import (
    Identity,
    LocalLayout,
    LocalParameters,
    action_names,
    action_unit,
    local_actor_layout,
    local_layout,
    observation_names,
    phase_parameters,
)
from sparsepolicy.envs.task import ExternalTask, TaskEnv, TaskLayout
from sparsepolicy.envs.task_checks import check_task
from sparsepolicy.envs.task_vector import TaskError, TaskVectorEnv, TaskWorkerError
from sparsepolicy.envs.vector import ParametricPDEVectorEnv

__all__ = [
    "ALLEN_CAHN_PARAMETERS",
    "BUILT_IN_PDES",
    "BURGERS_PARAMETERS",
    "CDR_PARAMETERS",
    "CNAB2",
    "ETDRK4",
    "FISHER_KPP_PARAMETERS",
    "HYDROGYM_KOLMOGOROV_PARAMETERS",
    "KDV_PARAMETERS",
    "KOLMOGOROV_PARAMETERS",
    "KS_PARAMETERS",
    "SOLVERS",
    "TRANSIENT_CACHE",
    "AllenCahn",
    "BatchedControl",
    "Burgers",
    "Chaos",
    "ControlState",
    "ConvectionDiffusionReaction",
    "DifferentiableControl",
    "ExactLinear",
    "ExternalTask",
    "FieldTerm",
    "FisherKPP",
    "IdentifiedPDE",
    "Identity",
    "KolmogorovFlow",
    "KortewegDeVries",
    "KuramotoSivashinsky",
    "KuramotoSivashinsky2D",
    "LayoutSymmetry",
    "LinearModes",
    "LocalLayout",
    "LocalParameters",
    "PDEBlowUp",
    "PDECheckError",
    "PDEDefinitionError",
    "PDEEntry",
    "ParameterSpace",
    "ParameterTerms",
    "ParametricPDE",
    "ParametricPDEEnv",
    "ParametricPDEVectorEnv",
    "PeriodicGrid",
    "PeriodicGrid2D",
    "Solver",
    "StepResult",
    "TaskEnv",
    "TaskError",
    "TaskLayout",
    "TaskVectorEnv",
    "TaskWorkerError",
    "Timeline",
    "TransientCache",
    "action_names",
    "action_unit",
    "build_control",
    "check_device",
    "check_pde",
    "check_task",
    "collocated_layout",
    "definition_failures",
    "ensure_registered",
    "entry_for_id",
    "field_library",
    "gaussian_actuators",
    "lattice_layout",
    "layout_symmetries",
    "leading_lyapunov_exponent",
    "linear_modes",
    "local_actor_layout",
    "local_layout",
    "make_vec",
    "observation_names",
    "pde_entry",
    "phase_parameters",
    "register_envs",
    "register_pde",
    "register_resolver",
    "registered_pdes",
    "require_valid_definition",
    "reynolds_from_hydrogym",
    "step_jacobian",
]


#: Kolmogorov flow on HydroGym's configuration: its grid, initial state and Reynolds numbers.
_HYDROGYM_KOLMOGOROV = functools.partial(
    KolmogorovFlow,
    initial_condition="hydrogym",
    n_points=64,
    per_side=8,
    parameters=HYDROGYM_KOLMOGOROV_PARAMETERS,
)

#: The PDEs that ship with sparsepolicy, by registry name.
BUILT_IN_PDES = {
    "ks": KuramotoSivashinsky,
    "ks-44": functools.partial(KuramotoSivashinsky, length=44.0, n_points=128, n_actuators=16),
    "ks-88": functools.partial(KuramotoSivashinsky, length=88.0, n_points=256, n_actuators=32),
    "ks-176": functools.partial(KuramotoSivashinsky, length=176.0, n_points=512, n_actuators=64),
    "ks-352": functools.partial(KuramotoSivashinsky, length=352.0, n_points=1024, n_actuators=128),
    "cdr": ConvectionDiffusionReaction,
    "burgers": Burgers,
    "allen-cahn": AllenCahn,
    "fisher-kpp": FisherKPP,
    "kdv": KortewegDeVries,
    "ks2d": KuramotoSivashinsky2D,
    "ks2d-8x8": functools.partial(KuramotoSivashinsky2D, per_side=8),
    "ks2d-16x16": functools.partial(KuramotoSivashinsky2D, length=44.0, n_points=64, per_side=16),
    "kolmogorov": KolmogorovFlow,
    "kolmogorov-8x8": functools.partial(KolmogorovFlow, per_side=8),
    "kolmogorov-hydrogym": _HYDROGYM_KOLMOGOROV,
    "kolmogorov-hydrogym-modal": functools.partial(
        _HYDROGYM_KOLMOGOROV, modal_wavenumbers=(4, 5, 6, 7)
    ),
}


#: Gymnasium ids of the built-in PDEs whose factory's name is not the id's.
BUILT_IN_IDS = {
    "ks-44": "sparsepolicy/KuramotoSivashinsky-L44-v0",
    "ks-88": "sparsepolicy/KuramotoSivashinsky-L88-v0",
    "ks-176": "sparsepolicy/KuramotoSivashinsky-L176-v0",
    "ks-352": "sparsepolicy/KuramotoSivashinsky-L352-v0",
    "ks2d-8x8": "sparsepolicy/KuramotoSivashinsky2D-8x8-v0",
    "ks2d-16x16": "sparsepolicy/KuramotoSivashinsky2D-16x16-v0",
    "kolmogorov-8x8": "sparsepolicy/KolmogorovFlow-8x8-v0",
    "kolmogorov-hydrogym": "sparsepolicy/KolmogorovFlow-HydroGym-v0",
    "kolmogorov-hydrogym-modal": "sparsepolicy/KolmogorovFlow-HydroGym-Modal-v0",
}


def register_envs() -> None:
    """Register the built-in PDEs and their gymnasium ids (idempotent)."""
    for name, factory in BUILT_IN_PDES.items():
        if not is_registered(name):  # entry points load on first lookup, not at import
            register_pde(name, factory, env_id=BUILT_IN_IDS.get(name))


def make_vec(env_id: str, num_envs: int, **kwargs: Any) -> ParametricPDEVectorEnv | TaskVectorEnv:
    """A batched vector env of a registered id: a PDE's (one array computation for all
    sub-envs) or an external task's (its envs in this process or in workers).

    Args:
        env_id: A registered gymnasium id (``PDEEntry.env_id``), e.g.
            ``"sparsepolicy/KuramotoSivashinsky-v0"``.
        num_envs: Number of sub-environments.
        **kwargs: ``mu``, ``sensor_noise``, ``autoreset_mode``, ``max_episode_steps``,
            ``device``; for a PDE also ``solver`` and PDE options, for a task ``workers``.
    """
    entry = entry_for_id(env_id)
    if entry.is_task:
        return TaskVectorEnv(num_envs, entry.pde, **kwargs)
    return ParametricPDEVectorEnv(num_envs=num_envs, pde=entry.name, **kwargs)
