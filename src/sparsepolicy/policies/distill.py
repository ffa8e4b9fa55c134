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

import importlib
import math
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from sparsepolicy.policies._validation import check_int, check_number
from sparsepolicy.policies.actors import SparsePolynomialActor
from sparsepolicy.policies.libraries import Library, PolynomialLibrary, library_from_config
from sparsepolicy.policies.regression import SparsePolynomialRegressor

__all__ = ["DISTILL_METHODS", "DistillationReport", "distill_policy", "require_method"]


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


@dataclass(frozen=True)
class _Regression:
    """The fit both methods make: ``target ~ theta @ Xi`` on the training pairs, and the options.

    Attributes:
        library: The feature library ``Theta``.
        obs: ``(n_train, n_inputs)`` observations.
        theta: ``(n_train, n_features)`` features of ``obs``.
        target: ``(n_train, n_actuators)`` ``atanh`` of the clipped teacher actions.
        threshold, alpha: STLSQ's options (``distill_policy``).
        l0_penalty, seed: The L0 regressor's options.
    """

    library: Library
    obs: np.ndarray
    theta: np.ndarray
    target: np.ndarray
    threshold: float
    alpha: float
    l0_penalty: float
    seed: int


def _fit_stlsq(fit: _Regression) -> np.ndarray:
    """STLSQ on column-normalised features and targets; coefficients ``(n_features, n_act)``."""
    from pysindy.optimizers import STLSQ  # importable: require_method checked

    theta, target = fit.theta, fit.target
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
        threshold=fit.threshold,
        alpha=fit.alpha * len(theta),
        normalize_columns=False,
        unbias=True,
    )
    optimizer.fit(theta / feature_scale, target / target_scale)
    # coef_ is (n_targets, n_features) in the normalised units; undo both scalings.
    return optimizer.coef_.T / feature_scale[:, None] * target_scale[None, :]


def _fit_l0(fit: _Regression) -> np.ndarray:
    """Our L0 regressor on the same targets; coefficients ``(n_features, n_act)``."""
    library = fit.library
    # SparsePolynomialRegressor builds its own PolynomialLibrary from (degree, include_bias,
    # input_names): the same columns as a full polynomial library's, and no other's.
    if type(library) is not PolynomialLibrary or library.parameter_degree is not None:
        raise ValueError(
            "library must be a PolynomialLibrary for method='l0' (SparsePolynomialRegressor "
            f"builds its own full polynomial features), got {library!r}; "
            "use method='stlsq' for other libraries"
        )
    regressor = SparsePolynomialRegressor(
        degree=library.degree,
        sparsity="l0",
        l0_penalty=fit.l0_penalty,
        include_bias=library.include_bias,
        input_names=list(library.input_names),
        random_state=fit.seed,
    ).fit(fit.obs, fit.target)
    return regressor.coef_


#: The fitters, by method: each returns the coefficients ``(n_features, n_actuators)``.
_FITTERS: dict[str, Callable[[_Regression], np.ndarray]] = {"stlsq": _fit_stlsq, "l0": _fit_l0}
DISTILL_METHODS = tuple(_FITTERS)


def require_method(method: str) -> None:
    """Fail now, not after training a teacher, if ``method`` cannot run here.

    Raises:
        ValueError: an unknown method.
        ImportError: ``"stlsq"`` without a working pysindy.
    """
    if method not in _FITTERS:
        raise ValueError(f"method must be one of {list(DISTILL_METHODS)}; got {method!r}")
    if method == "stlsq":
        try:
            importlib.import_module("pysindy.optimizers")
        except ImportError as err:  # missing, or installed but broken
            raise ImportError(_NEEDS_PYSINDY) from err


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
    require_method(method)
    library = library_from_config(library.config() if isinstance(library, Library) else library)
    obs, actions = _check_pairs(obs, actions, library)
    threshold = check_number("threshold", threshold)
    l0_penalty = check_number("l0_penalty", l0_penalty)
    alpha = check_number("alpha", alpha)
    action_clip = _check_fraction("action_clip", action_clip, 0.0, 1.0, closed_low=False)
    holdout = _check_fraction("holdout", holdout, 0.0, 1.0, closed_low=True)
    seed = check_int("seed", seed, 0)
    train, held = _split(len(obs), holdout, seed)

    # The law keeps the form a = tanh(Theta(s) Xi) of eq. 17 (the actor's squashing), so it is
    # exported and saved like a learned sparse policy and its actions stay in [-1, 1] on any
    # state; a polynomial fitted to a directly would leave the bounds off the data. Fitting in
    # atanh space makes that a linear regression; the clip keeps saturated actions finite.
    target = np.arctanh(np.clip(actions[train], -action_clip, action_clip))
    with torch.no_grad():
        theta = library(torch.from_numpy(obs[train])).numpy()
    feature_rank = _feature_rank(theta)
    fit = _Regression(library, obs[train], theta, target, threshold, alpha, l0_penalty, seed)
    actor = _distilled_actor(library, actions.shape[1], _FITTERS[method](fit))

    # Score the returned (float32) coefficients, evaluated in float64, so the report describes
    # exactly the law that is exported.
    xi = actor.dictionary.coefficients().double()
    train_r2, train_rmse, train_overall = _scores(library, xi, obs[train], actions[train])
    if len(held):
        holdout_r2, holdout_rmse, holdout_overall = _scores(library, xi, obs[held], actions[held])
    else:
        holdout_r2 = holdout_rmse = holdout_overall = None
    report = DistillationReport(
        method=method,
        n_samples=len(obs),
        n_train=len(train),
        n_holdout=len(held),
        active_terms=actor.active_terms().count,
        n_features=library.n_features,
        feature_rank=feature_rank,
        clipped_fraction=float((np.abs(actions[train]) > action_clip).mean()),
        train_r2=train_r2,
        train_rmse=train_rmse,
        train_action_rmse=train_overall,
        holdout_r2=holdout_r2,
        holdout_rmse=holdout_rmse,
        holdout_action_rmse=holdout_overall,
    )
    return actor, report


def _check_pairs(obs: Any, actions: Any, library: Library) -> tuple[np.ndarray, np.ndarray]:
    """``obs`` and ``actions`` as float64 arrays, checked against each other and ``library``."""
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
    return obs, actions


def _scores(
    library: Library, xi: torch.Tensor, obs: np.ndarray, actions: np.ndarray
) -> tuple[tuple[float, ...], tuple[float, ...], float]:
    """``_action_metrics`` of the law ``tanh(Theta(obs) xi)`` against the ``actions``."""
    with torch.no_grad():
        predicted = torch.tanh(library(torch.from_numpy(obs)) @ xi).numpy()
    return _action_metrics(predicted, actions)


def _split(n: int, holdout: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Row indices ``(train, held)`` of ``n`` pairs shuffled by ``seed``, a ``holdout`` fraction
    held out (at least one row unless ``holdout`` is 0)."""
    n_holdout = 0 if holdout == 0 else max(1, round(holdout * n))
    if n - n_holdout < 1:
        raise ValueError(
            f"obs has {n} rows: too few to hold out a fraction holdout={holdout:g} and still fit"
        )
    order = np.random.default_rng(seed).permutation(n)
    return order[n_holdout:], order[:n_holdout]


def _feature_rank(theta: np.ndarray) -> int:
    """The numerical rank of the ``(n, n_features)`` features, with a warning below full rank."""
    # Dependent columns (an input constant over all rollouts, e.g. mu when the teacher ran at one
    # parameter value, or fewer pairs than features) let the fit move weight between aliased
    # terms (x1 and x1 mu / mu0): exact on the data, wrong elsewhere, and no error shows it.
    rms = np.sqrt(np.square(theta).mean(axis=0))
    rank = int(np.linalg.matrix_rank(theta / np.where(rms > 0, rms, 1.0)))
    if rank < theta.shape[1]:
        warnings.warn(
            f"the library's {theta.shape[1]} features have rank {rank} on the "
            "training pairs: the law is not identifiable (is an input constant over the "
            "rollouts, or are there fewer pairs than features?); it fits the data but its "
            "coefficients are arbitrary among aliased terms",
            UserWarning,
            stacklevel=3,  # distill_policy's caller
        )
    return rank


def _distilled_actor(library: Library, n_actuators: int, coef: np.ndarray) -> SparsePolynomialActor:
    """A ``SparsePolynomialActor`` (eval mode, sparsity "none") with the coefficients ``coef``
    ``(n_features, n_actuators)``."""
    # Building the actor draws its (zero-width) initial coefficients from torch's global
    # generator; fork it so distilling leaves the caller's random stream untouched.
    with torch.random.fork_rng(devices=[]):
        actor = SparsePolynomialActor(
            library.n_inputs, n_actuators, library, sparsity="none", init_bound=0.0
        )
    with torch.no_grad():
        actor.dictionary.xi.copy_(torch.from_numpy(coef))
    return actor.eval()
