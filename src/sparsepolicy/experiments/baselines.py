"""Proportional feedback: the strongest law with one term per actuator, and every table's
second reference beside the zero action.

Each actuator pushes against its own sensor up to its bound, ``a_i = -tanh(K s_i)``, with
``s_i`` the sensor at actuator ``i``'s peak (or, where no sensor sits there, as on CDR, the mean
of the two nearest ones on a 1-D periodic grid). The gain ``K`` is chosen from
:data:`FEEDBACK_GAINS` on the validation set, by the best mean clean return, as the protocol
selects a run's policy; it is never fitted on a test set. A learned law earns its terms only
where it beats this one (docs/results.md, "The one-term baseline").
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from sparsepolicy.envs import ExternalTask
from sparsepolicy.experiments.config import TrainConfig
from sparsepolicy.experiments.evaluate import evaluate_policy, evaluation_plan

__all__ = ["FEEDBACK_GAINS", "actuator_sensors", "feedback_policy", "selected_feedback"]

#: The gains the validation set chooses from: from a gentle law to one at its bound at once
#: (Kolmogorov flow on 8 x 8 jets takes 1, the 1-D PDEs 3 to 30: docs/results.md).
FEEDBACK_GAINS = (0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0)


def actuator_sensors(pde) -> np.ndarray | None:
    """``(n_actuators, n_sensors)`` weights: row ``i`` reads the sensor at actuator ``i``'s
    peak, or averages the two nearest sensors of a 1-D periodic grid where none sits there;
    ``None`` for a 2-D layout whose actuators' peaks are not sensors (no pair to take), or
    for an external task (its sensors have no positions)."""
    if isinstance(pde, ExternalTask):
        return None
    shapes = np.asarray(pde.actuators).reshape(pde.n_actuators, -1)
    sensors = np.asarray(pde.sensor_indices).ravel()
    weights = np.zeros((pde.n_actuators, len(sensors)))
    n_points = shapes.shape[1]
    for i, peak in enumerate(shapes.argmax(axis=1)):
        if peak in sensors:
            weights[i, np.flatnonzero(sensors == peak)[0]] = 1.0
            continue
        if np.asarray(pde.actuators).ndim != 2:
            return None
        gap = np.abs(sensors - peak)
        distance = np.minimum(gap, n_points - gap)  # periodic
        weights[i, np.argsort(distance, kind="stable")[:2]] = 0.5
    return weights


def feedback_policy(weights: np.ndarray, gain: float) -> Callable[[np.ndarray], np.ndarray]:
    """``obs (n, obs_dim) -> a = -tanh(gain * s) (n, n_actuators)``, ``s = sensors @ weights.T``
    (the sensors are the observation's first ``weights.shape[1]`` entries)."""
    n_sensors = weights.shape[1]

    def policy(obs: np.ndarray) -> np.ndarray:
        return -np.tanh(gain * (obs[:, :n_sensors] @ weights.T)).astype(np.float32)

    return policy


def selected_feedback(
    config: TrainConfig, gains: tuple[float, ...] = FEEDBACK_GAINS
) -> tuple[float, list[dict[str, Any]]] | None:
    """The gain of :data:`FEEDBACK_GAINS` with the best mean clean validation return on the
    evaluation plan of ``config``, and that law's evaluation rows (validation included);
    ``None`` where :func:`actuator_sensors` finds no sensor for an actuator."""
    pde = config.pde_entry.pde
    weights = actuator_sensors(pde)
    if weights is None:
        return None
    plan = evaluation_plan(pde.parameters, config)
    validation = [entry for entry in plan if entry[0] == "validation"]

    def evaluate(gain, entries):
        policy = feedback_policy(weights, gain)
        return evaluate_policy(config.pde_entry.env_id, policy, entries, config.max_episode_steps)

    scores = [np.mean([r["return"] for r in evaluate(g, validation)]) for g in gains]
    gain = gains[int(np.argmax(scores))]  # the first of ties
    return gain, evaluate(gain, plan)
