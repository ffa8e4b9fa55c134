"""Post-hoc distillation of a trained policy into a sparse polynomial law (the SINDy-RL baseline).

Instead of learning the sparse policy inside the RL loop (the paper's approach), fit one afterwards
to ``(observation, action)`` pairs from a trained DNN policy's deterministic rollouts, one law
per actuator, and return it as a ``SparsePolynomialActor`` (sparsity ``"none"``) so evaluation,
equation export and save/load treat it like any other polynomial policy.

The law keeps the actor's form ``a = tanh(Theta(s) Xi)`` (the paper's eq. 17), so the regression
target is ``atanh`` of the teacher's actions. Two sparse regressions are offered on the same
targets and features: sequentially thresholded least squares (pysindy's ``STLSQ``, what SINDy-RL
uses) and this package's L0 ``SparsePolynomialRegressor``.
"""

from __future__ import annotations

import importlib.util
import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from sparsepolicy.policies._validation import check_int, check_number
from sparsepolicy.policies.actors import SparsePolynomialActor
from sparsepolicy.policies.libraries import Library, PolynomialLibrary, library_from_config
from sparsepolicy.policies.regression import SparsePolynomialRegressor

__all__ = ["DISTILL_METHODS", "DistillationReport", "distill_policy", "require_method"]

DISTILL_METHODS = ("stlsq", "l0")


@dataclass(frozen=True)
class DistillationReport:
    """How well a distilled law reproduces the teacher's actions.

    All errors are of the action itself (after ``tanh``, in the teacher's normalised units), not
    of the ``atanh`` target the regression fits: that is what the law is used for, and it does
    not blow up where the teacher saturates.

    ``R^2`` is ``1 - SSE / SST`` per actuator; for an actuator whose actions are constant on a
    split (``SST = 0``) it is 1 for an exact fit and 0 otherwise (scikit-learn's convention), so
    the report stays finite and JSON-serialisable.

    Attributes:
        method: ``"stlsq"`` or ``"l0"``.
        n_samples: Number of ``(obs, action)`` pairs given.
        n_train: Pairs the law was fitted on.
        n_holdout: Pairs held out for the ``holdout_*`` metrics (0 when ``holdout=0``).
        active_terms: Nonzero coefficients of the returned actor, all actuators together.
        n_features: Columns of the library.
        feature_rank: Numerical rank of the library's feature matrix on the training pairs; below
            ``n_features`` the law is not identifiable from these rollouts (a warning is issued).
        clipped_fraction: Fraction of training action entries with ``|a| > action_clip``, whose
            targets were clipped (a large value means the teacher saturates and the law is biased
            there).
        train_r2: Per-actuator action ``R^2`` on the training pairs, ``(n_actuators,)``.
        train_rmse: Per-actuator action RMSE on the training pairs.
        train_action_rmse: RMSE over all training action entries.
        holdout_r2: As ``train_r2`` on the held-out pairs; ``None`` when ``n_holdout == 0``.
        holdout_rmse: As ``train_rmse`` on the held-out pairs; ``None`` when ``n_holdout == 0``.
        holdout_action_rmse: As ``train_action_rmse`` on the held-out pairs, or ``None``.
    """

    method: str
    n_samples: int
    n_train: int
    n_holdout: int
    active_terms: int
    n_features: int
    feature_rank: int
    clipped_fraction: float
    train_r2: tuple[float, ...]
    train_rmse: tuple[float, ...]
    train_action_rmse: float
    holdout_r2: tuple[float, ...] | None
    holdout_rmse: tuple[float, ...] | None
    holdout_action_rmse: float | None

    def to_dict(self) -> dict[str, Any]:
        """The report as plain JSON types (tuples as lists, ``None`` as is)."""
        return {
            name: list(value) if isinstance(value, tuple) else value
            for name, value in self.__dict__.items()
        }


def _as_2d_array(name: str, value: Any, columns: str) -> np.ndarray:
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().numpy()
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a numeric array, got {type(value).__name__}") from err
    if array.ndim != 2:
        raise ValueError(f"{name} must have shape (N, {columns}), got shape {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return array


def _check_fraction(name: str, value: Any, low: float, high: float, closed_low: bool) -> float:
    value = check_number(name, value)
    if not (low <= value if closed_low else low < value) or not value < high:
        bounds = f"{'[' if closed_low else '('}{low:g}, {high:g})"
        raise ValueError(f"{name} must be in {bounds}, got {value!r}")
    return value


def _action_metrics(
    predicted: np.ndarray, actions: np.ndarray
) -> tuple[tuple[float, ...], tuple[float, ...], float]:
    """Per-actuator ``R^2`` and RMSE, and the overall RMSE, of ``(n, n_actuators)`` actions."""
    sse = np.square(predicted - actions).sum(axis=0)
    sst = np.square(actions - actions.mean(axis=0)).sum(axis=0)
    r2 = np.where(sst > 0, 1 - sse / np.where(sst > 0, sst, 1.0), np.where(sse == 0, 1.0, 0.0))
    rmse = np.sqrt(sse / len(actions))
    overall = math.sqrt(float(sse.sum()) / actions.size)
    return tuple(map(float, r2)), tuple(map(float, rmse)), overall


_NEEDS_PYSINDY = "method='stlsq' needs pysindy; install it with `pip install sparsepolicy[distill]`"


def require_method(method: str) -> None:
    """Fail now, not after training a teacher, if ``method`` cannot run here.

    Raises:
        ValueError: an unknown method.
        ImportError: ``"stlsq"`` without pysindy.
    """
    if method not in DISTILL_METHODS:
        raise ValueError(f"method must be one of {list(DISTILL_METHODS)}; got {method!r}")
    if method == "stlsq" and importlib.util.find_spec("pysindy") is None:
        raise ImportError(_NEEDS_PYSINDY)


def _fit_stlsq(theta: np.ndarray, target: np.ndarray, threshold: float, alpha: float) -> np.ndarray:
    """STLSQ on column-normalised features and targets; coefficients ``(n_features, n_act)``."""
    require_method("stlsq")
    try:
        from pysindy.optimizers import STLSQ
    except ImportError as err:  # installed but broken
        raise ImportError(_NEEDS_PYSINDY) from err

    n = len(theta)
    # Scale so that the threshold means the same on any data: features to unit RMS and each
    # target to unit standard deviation, making a normalised coefficient the RMS contribution of
    # its term as a fraction of the target's spread. STLSQ's own normalize_columns divides by
    # the L2 norm, sqrt(N) times the RMS, so its threshold would shrink like 1/sqrt(N) and keep
    # ever more terms as rollouts grow. Zero columns/targets get scale 1 (nothing to normalise).
    feature_scale = np.sqrt(np.square(theta).mean(axis=0))
    feature_scale[feature_scale == 0] = 1.0
    target_scale = target.std(axis=0)
    target_scale[target_scale == 0] = 1.0
    # The ridge term alpha ||w||^2 competes with a sum over N samples: scale it by N so alpha is
    # per-sample (relative to the unit diagonal of the normalised Gram matrix). It only conditions
    # the support search; unbias=True refits the final support by plain least squares.
    optimizer = STLSQ(
        threshold=threshold,
        alpha=alpha * n,
        normalize_columns=False,
        unbias=True,
    )
    optimizer.fit(theta / feature_scale, target / target_scale)
    # coef_ is (n_targets, n_features) in the normalised units; undo both scalings.
    return optimizer.coef_.T / feature_scale[:, None] * target_scale[None, :]


def _fit_l0(
    library: Library,
    obs: np.ndarray,
    target: np.ndarray,
    l0_penalty: float,
    seed: int,
) -> np.ndarray:
    """Our L0 regressor on the same targets; coefficients ``(n_features, n_act)``."""
    # SparsePolynomialRegressor builds its own PolynomialLibrary from (degree, include_bias,
    # input_names), so only polynomial libraries have an equivalent; check the columns match.
    if type(library) is not PolynomialLibrary or library.parameter_degree is not None:
        raise ValueError(
            "library must be a PolynomialLibrary for method='l0' (SparsePolynomialRegressor "
            f"builds its own full polynomial features), got {library!r}; "
            "use method='stlsq' for other libraries"
        )
    regressor = SparsePolynomialRegressor(
        degree=library.degree,
        sparsity="l0",
        l0_penalty=l0_penalty,
        include_bias=library.include_bias,
        input_names=list(library.input_names),
        random_state=seed,
    ).fit(obs, target)
    if not torch.equal(regressor.model_.library.powers, library.powers):
        raise RuntimeError("internal: the regressor's polynomial columns differ from library's")
    return regressor.coef_


def distill_policy(
    obs: Any,
    actions: Any,
    library: Library | Mapping[str, Any],
    method: str = "stlsq",
    *,
    threshold: float = 0.05,
    l0_penalty: float = 3e-3,
    alpha: float = 1e-5,
    action_clip: float = 0.995,
    holdout: float = 0.2,
    seed: int = 0,
) -> tuple[SparsePolynomialActor, DistillationReport]:
    """Fit a sparse law ``a = tanh(Theta(s) Xi)`` per actuator to a teacher's actions.

    The pairs are shuffled (by ``seed``) and a ``holdout`` fraction is kept out of the fit for
    the report. The regression target is ``atanh(clip(a, -action_clip, action_clip))``.

    Args:
        obs: ``(N, n_inputs)`` observations, as the teacher saw them (the returned actor takes
            the same inputs; no normalisation is applied). Array-like or torch tensor.
        actions: ``(N, n_actuators)`` deterministic teacher actions, normalised to ``[-1, 1]``.
        library: The feature library ``Theta`` or its ``config()``; ``library.n_inputs`` must
            equal ``n_inputs``. Its ``input_names`` name the variables in ``equations()``. The
            actor gets its own copy.
        method: ``"stlsq"`` (pysindy's sequentially thresholded least squares, needs the
            ``distill`` extra) or ``"l0"`` (``SparsePolynomialRegressor``; needs a
            ``PolynomialLibrary``).
        threshold: STLSQ only. A term is kept while its RMS contribution ``|xi_f| rms(Theta_f)``
            is at least ``threshold`` times the target's standard deviation, independent of the
            number of samples and of the units of features and actions. The default 0.05 is
            roughly the L0 default's strength (a term must explain ``~0.05^2`` of the variance).
        l0_penalty: L0 only: ``SparsePolynomialRegressor``'s weight per active term, relative to
            the target variance.
        alpha: STLSQ only: ridge weight per sample on the normalised coefficients, conditioning
            the support search; the final support is refitted without it.
        action_clip: Actions are clipped to ``[-action_clip, action_clip]`` before ``atanh``, in
            ``(0, 1)``: a saturated teacher's ``a = +-1`` would give infinite targets.
        holdout: Fraction of pairs held out for the report, in ``[0, 1)``.
        seed: Seed of the shuffle and, for ``"l0"``, of the regressor.

    Returns:
        ``(actor, report)``: a ``SparsePolynomialActor`` in eval mode (float32, sparsity
        ``"none"``, ``action_scale`` 1) whose coefficients are the fitted law, and a
        ``DistillationReport`` of that actor's action errors on the training and held-out pairs.

    Raises:
        ValueError: Naming the argument, on bad shapes, non-finite values, actions outside
            ``[-1, 1]``, an unknown ``method``, or parameters out of range.
        ImportError: If ``method="stlsq"`` and pysindy is not installed.

    Warns:
        UserWarning: If the features are linearly dependent on the training pairs (see
            ``DistillationReport.feature_rank``).
    """
    if not isinstance(library, (Library, Mapping)):
        raise ValueError(f"library must be a Library or its config, got {type(library).__name__}")
    library = library_from_config(library.config() if isinstance(library, Library) else library)
    if method not in DISTILL_METHODS:
        raise ValueError(f"method must be one of {DISTILL_METHODS}, got {method!r}")
    obs = _as_2d_array("obs", obs, "n_inputs")
    actions = _as_2d_array("actions", actions, "n_actuators")
    if obs.shape[1] != library.n_inputs:
        raise ValueError(
            f"obs must have library.n_inputs={library.n_inputs} columns, got {obs.shape[1]}"
        )
    if len(actions) != len(obs):
        raise ValueError(
            f"obs and actions must have the same number of rows, got {len(obs)} and {len(actions)}"
        )
    if actions.shape[1] == 0:
        raise ValueError("actions must have at least one column (actuator)")
    if np.abs(actions).max(initial=0.0) > 1:
        raise ValueError(
            "actions must be normalised to [-1, 1], got values in "
            f"[{actions.min():g}, {actions.max():g}]"
        )
    threshold = check_number("threshold", threshold)
    l0_penalty = check_number("l0_penalty", l0_penalty)
    alpha = check_number("alpha", alpha)
    action_clip = _check_fraction("action_clip", action_clip, 0.0, 1.0, closed_low=False)
    holdout = _check_fraction("holdout", holdout, 0.0, 1.0, closed_low=True)
    seed = check_int("seed", seed, 0)

    n = len(obs)
    n_holdout = 0 if holdout == 0 else max(1, round(holdout * n))
    if n - n_holdout < 1:
        raise ValueError(
            f"obs has {n} rows: too few to hold out a fraction holdout={holdout:g} and still fit"
        )
    order = np.random.default_rng(seed).permutation(n)
    train, held = order[n_holdout:], order[:n_holdout]

    # The law keeps the form a = tanh(Theta(s) Xi) of eq. 17 (the actor's squashing), so it is
    # exported and saved like a learned sparse policy and its actions stay in [-1, 1] on any
    # state; a polynomial fitted to a directly would leave the bounds off the data. Fitting in
    # atanh space makes that a linear regression; the clip keeps saturated actions finite.
    target = np.arctanh(np.clip(actions[train], -action_clip, action_clip))
    clipped_fraction = float((np.abs(actions[train]) > action_clip).mean())

    with torch.no_grad():
        theta = library(torch.from_numpy(obs[train])).numpy()
    # Dependent columns (an input constant over all rollouts, e.g. mu when the teacher ran at one
    # parameter value, or fewer pairs than features) let the fit move weight between aliased
    # terms (x1 and x1 mu / mu0): exact on the data, wrong elsewhere, and no error shows it.
    rms = np.sqrt(np.square(theta).mean(axis=0))
    feature_rank = int(np.linalg.matrix_rank(theta / np.where(rms > 0, rms, 1.0)))
    if feature_rank < library.n_features:
        warnings.warn(
            f"the library's {library.n_features} features have rank {feature_rank} on the "
            "training pairs: the law is not identifiable (is an input constant over the "
            "rollouts, or are there fewer pairs than features?); it fits the data but its "
            "coefficients are arbitrary among aliased terms",
            UserWarning,
            stacklevel=2,
        )
    if method == "stlsq":
        coef = _fit_stlsq(theta, target, threshold, alpha)
    else:
        coef = _fit_l0(library, obs[train], target, l0_penalty, seed)

    # Building the actor draws its (zero-width) initial coefficients from torch's global
    # generator; fork it so distilling leaves the caller's random stream untouched.
    with torch.random.fork_rng(devices=[]):
        actor = SparsePolynomialActor(
            obs.shape[1], actions.shape[1], library, sparsity="none", init_bound=0.0
        )
    with torch.no_grad():
        actor.dictionary.xi.copy_(torch.from_numpy(coef))
    actor.eval()

    # Score the returned (float32) coefficients, evaluated in float64, so the report describes
    # exactly the law that is exported.
    xi = actor.dictionary.coefficients().double()

    def predict(rows: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return torch.tanh(library(torch.from_numpy(obs[rows])) @ xi).numpy()

    train_r2, train_rmse, train_overall = _action_metrics(predict(train), actions[train])
    if n_holdout:
        holdout_r2, holdout_rmse, holdout_overall = _action_metrics(predict(held), actions[held])
    else:
        holdout_r2 = holdout_rmse = holdout_overall = None
    report = DistillationReport(
        method=method,
        n_samples=n,
        n_train=len(train),
        n_holdout=n_holdout,
        active_terms=actor.active_terms().count,
        n_features=library.n_features,
        feature_rank=feature_rank,
        clipped_fraction=clipped_fraction,
        train_r2=train_r2,
        train_rmse=train_rmse,
        train_action_rmse=train_overall,
        holdout_r2=holdout_r2,
        holdout_rmse=holdout_rmse,
        holdout_action_rmse=holdout_overall,
    )
    return actor, report
