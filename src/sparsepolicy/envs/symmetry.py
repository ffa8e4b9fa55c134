"""Shift symmetry of a PDE's actuation: what a shared, local control law needs to know.

On a periodic domain with evenly spaced, identical actuators and sensors, shifting the state by
one actuator spacing maps the control problem onto itself, up to how the parameter acts at the
new place. A law shared by every actuator then needs, per actuator, the sensors in a window
around it (in the same relative order for every actuator) and the parameter as it acts there
(KS: the forcing ``mu cos(4 pi x / 22)`` at the actuator). :func:`local_layout` derives the
windows from the PDE's sensor and actuator placement, checks that the placement is
shift-equivariant, and takes the local parameter features from
:meth:`~sparsepolicy.envs.pde.ParametricPDE.local_parameters`. The policy layer receives the
result as plain arrays (``sparsepolicy.policies.LocalPolynomialActor``): envs and policies
never import each other.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "LocalLayout",
    "LocalParameters",
    "local_actor_layout",
    "local_layout",
    "observation_names",
]


@dataclass(frozen=True)
class LocalParameters:
    """The parameter as it acts at each actuator: feature ``k`` of actuator ``i`` is
    ``sum_p weights[i, k, p] * mu_p`` (physical ``mu``).

    Attributes:
        weights: ``(Na, K, P)`` floats.
        names: ``K`` identifiers (the law's variables, e.g. ``fc``, ``fs``).
        descriptions: ``K`` texts saying what each is (``mu cos(4 pi x_i / 22)``).
    """

    weights: np.ndarray
    names: tuple[str, ...]
    descriptions: tuple[str, ...]


@dataclass(frozen=True)
class LocalLayout:
    """Per actuator, the inputs of a shared local law.

    Attributes:
        sensor_windows: ``(Na, W)`` sensor numbers (``0 .. Ns - 1``, the observation's
            columns) of actuator ``i``'s window, ordered by their offset from the actuator,
            the same offsets for every actuator.
        window_names: ``W`` relative names: ``m0`` the sensor at the actuator, ``mL1, mL2, ..``
            the nearest to its left, ``mR1, mR2, ..`` to its right.
        offsets: ``(W,)`` the sensors' offsets from their actuator, in grid cells.
        parameters: The local parameter features.
    """

    sensor_windows: np.ndarray
    window_names: tuple[str, ...]
    offsets: np.ndarray
    parameters: LocalParameters

    @property
    def n_actuators(self) -> int:
        return self.sensor_windows.shape[0]


def _signed_offsets(sensors: np.ndarray, centres: np.ndarray, n_points: int) -> np.ndarray:
    """``(Na, Ns)`` periodic offset of each sensor from each actuator, in ``[-N/2, N/2)``."""
    d = sensors[None, :] - centres[:, None]
    return (d + n_points // 2) % n_points - n_points // 2


def local_layout(pde, window: int) -> LocalLayout:
    """The local layout of ``pde`` with ``window`` sensors per actuator.

    Args:
        pde: A :class:`~sparsepolicy.envs.pde.ParametricPDE`.
        window: Sensors per actuator, the nearest ones (``1 <= window <= n_sensors``; odd for
            collocated sensors, so that the window is symmetric; ties go left).

    Raises:
        ValueError: ``window`` out of range, or a placement that is not shift-equivariant
            (actuators that are not shifts of each other, or sensors at different offsets
            from their actuators), named.
    """
    n_sensors = pde.n_sensors
    if int(window) != window or not 1 <= window <= n_sensors:
        raise ValueError(f"window must be an integer in [1, n_sensors={n_sensors}]; got {window}")
    window = int(window)
    cls = type(pde).__name__
    shapes = np.asarray(pde.actuators, dtype=np.float64)
    n_points = pde.grid.n_points
    centres = np.argmax(shapes, axis=1)
    for i in range(1, len(shapes)):
        shifted = np.roll(shapes[0], centres[i] - centres[0])
        if not np.allclose(shapes[i], shifted, rtol=0.0, atol=1e-12 * np.abs(shapes).max()):
            raise ValueError(
                f"{cls}: actuator {i + 1} is not actuator 1 shifted to its centre; a local "
                "law shared by the actuators needs identical actuators"
            )
    sensors = np.asarray(pde.sensor_indices, dtype=np.int64)
    offsets = _signed_offsets(sensors, centres, n_points)
    # nearest first, ties to the left (stable on (|d|, d)), then the chosen ones left to right
    order = np.lexsort((offsets, np.abs(offsets)), axis=1)[:, :window]
    chosen = np.take_along_axis(offsets, order, axis=1)
    by_offset = np.argsort(chosen, axis=1, kind="stable")
    windows = np.take_along_axis(order, by_offset, axis=1)  # sensor numbers: observation columns
    window_offsets = np.take_along_axis(chosen, by_offset, axis=1)
    if not np.all(window_offsets == window_offsets[0]):
        raise ValueError(
            f"{cls}: the sensors sit at different offsets from their actuators "
            f"({window_offsets.tolist()}); a shared local law needs the same window for each"
        )
    offsets0 = window_offsets[0]
    left = sorted(-offsets0[offsets0 < 0])  # distances, nearest first
    right = sorted(offsets0[offsets0 > 0])
    names = [
        "m0" if d == 0 else f"mL{left.index(-d) + 1}" if d < 0 else f"mR{right.index(d) + 1}"
        for d in offsets0
    ]
    parameters = pde.local_parameters()
    expected = (len(shapes), len(parameters.names), pde.parameters.dim)
    if np.shape(parameters.weights) != expected:
        raise ValueError(
            f"{cls}.local_parameters().weights must have shape (n_actuators, K, P) = "
            f"{expected}; got {np.shape(parameters.weights)}"
        )
    if len(parameters.descriptions) != len(parameters.names):
        raise ValueError(f"{cls}.local_parameters(): one description per name")
    return LocalLayout(windows, tuple(names), offsets0.astype(np.float64), parameters)


def observation_names(pde) -> list[str]:
    """``m1..m_Ns`` then the parameter names (the policy's variables)."""
    return [f"m{i + 1}" for i in range(pde.n_sensors)] + list(pde.parameters.names)


def local_actor_layout(pde, window: int) -> dict[str, Any]:
    """The ``LocalPolynomialActor`` arguments that describe ``pde``'s local layout with
    ``window`` sensors per actuator (``pde.local_layout``), on its observation (sensors, then
    the observed parameters): pass them with ``obs_dim``, ``act_dim`` and the sparsity
    settings (also as ``policy_kwargs={"local": ...}`` of the SB3 policy).

    The local parameter maps act on the *observed* parameters, and feature ``k`` keeps the
    observation's scale of the parameters it is made of (KS: ``fc`` is ``10 mu cos(4 pi x_i /
    L)`` as ``10 mu`` is observed), so the law's inputs are O(1) like the polynomial agents';
    a feature of parameters observed at different scales is left in physical units.
    """
    layout = pde.local_layout(window)
    weights = np.asarray(layout.parameters.weights, dtype=np.float64)
    obs_scale = np.asarray(pde.parameters.obs_scale, dtype=np.float64)  # physical per observed
    observed = weights * obs_scale[None, None, :]  # on observed parameters, physical units
    for k in range(weights.shape[1]):
        scales = set(obs_scale[np.any(weights[:, k, :] != 0, axis=0)].tolist())
        if len(scales) == 1:
            observed[:, k, :] /= scales.pop()
    return {
        "sensor_windows": layout.sensor_windows.tolist(),
        "window_names": list(layout.window_names),
        "parameter_columns": list(range(pde.n_sensors, pde.n_sensors + pde.parameters.dim)),
        "parameter_weights": observed.tolist(),
        "parameter_names": list(layout.parameters.names),
        "parameter_descriptions": list(layout.parameters.descriptions),
        "observation_names": observation_names(pde),
    }
