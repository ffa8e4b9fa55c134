"""A supervised, sklearn-style front end to the sparse dictionary model (no ``tanh``)."""

from __future__ import annotations

import inspect
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import torch

from sparsepolicy.policies._validation import check_int, check_number
from sparsepolicy.policies.dictionary import SPARSITIES, SparseDictionary
from sparsepolicy.policies.equations import Equations, build_equations
from sparsepolicy.policies.libraries import PolynomialLibrary

__all__ = ["SparsePolynomialRegressor", "thresholded_least_squares"]


def _as_float_array(name: str, value: Any, ndims: tuple[int, ...]) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.ndim not in ndims:
        raise ValueError(
            f"{name} must have {' or '.join(map(str, ndims))} dimensions, got shape {array.shape}"
        )
    if not np.isfinite(array).all():
        raise ValueError(f"{name} must be finite")
    return array


def _adam(
    params: Iterable[torch.Tensor], lr: float, steps: int, loss: Callable[[], torch.Tensor]
) -> None:
    optimizer = torch.optim.Adam(params, lr=lr)
    for _ in range(steps):
        optimizer.zero_grad()
        loss().backward()
        optimizer.step()


def contribution_floor(
    theta: np.ndarray, y: np.ndarray, tolerance: float
) -> tuple[np.ndarray, np.ndarray]:
    """The thresholding rule's two sides: each feature's RMS ``rms(theta_f)``, ``(n_features,
    1)``, and the smallest kept contribution ``tolerance`` times each output's std (1 where
    it is 0), ``(n_outputs,)``. A term is kept while ``|coef_f| rms(theta_f)`` reaches it."""
    y2 = y[:, None] if y.ndim == 1 else y
    std = y2.std(axis=0)
    return np.sqrt(np.square(theta).mean(axis=0))[:, None], tolerance * np.where(std > 0, std, 1.0)


def thresholded_least_squares(
    theta: np.ndarray, y: np.ndarray, tolerance: float, coef: np.ndarray | None = None
) -> np.ndarray:
    """SINDy's sequentially thresholded least squares, by contribution: drop the terms whose
    RMS contribution ``|coef_f| rms(theta_f)`` is below ``tolerance`` times the output's
    standard deviation, refit the rest by least squares, until no term drops.

    Args:
        theta: Features ``(n_samples, n_features)``.
        y: Targets ``(n_samples,)`` or ``(n_samples, n_outputs)``.
        tolerance: Smallest kept contribution, relative to the output's std.
        coef: Coefficients to start from, shaped as the result; a zero is a dropped term
            (default: least squares on every feature).

    Returns:
        The coefficients ``(n_features,)`` for a 1-D ``y``, else ``(n_features, n_outputs)``,
        exact zeros off the support.
    """
    y2 = y[:, None] if y.ndim == 1 else y

    def refit(keep: np.ndarray) -> np.ndarray:
        out = np.zeros(keep.shape)
        for j in range(y2.shape[1]):
            columns = np.flatnonzero(keep[:, j])
            if len(columns):
                out[columns, j] = np.linalg.lstsq(theta[:, columns], y2[:, j], rcond=None)[0]
        return out

    full = np.ones((theta.shape[1], y2.shape[1]), bool)
    coef = refit(full) if coef is None else np.asarray(coef, np.float64).reshape(full.shape)
    rms, floor = contribution_floor(theta, y2, tolerance)
    keep = coef != 0
    for _ in range(theta.shape[1] + 1):  # each pass drops a term or stops
        keep &= np.abs(coef) * rms >= floor
        coef = refit(keep)
        if not (keep & (np.abs(coef) * rms < floor)).any():
            break
    keep &= coef != 0
    coef = coef * keep
    return coef[:, 0] if y.ndim == 1 else coef


class SparsePolynomialRegressor:
    """Fit ``Y ~ Theta(X) Xi`` with ``Theta`` all monomials up to ``degree``, sparse by L0 or L1.

    The same ``SparseDictionary`` the actor uses, trained by full-batch Adam in float64 on

        sum_j mean_i (Theta(X) (Xi . Z) - Y)_ij^2 / var(Y_j) / n_outputs + penalty,

    i.e. the squared error relative to each output's variance, so that the penalty weights mean
    the same for data of any scale (with L0 a term must explain about ``l0_penalty`` of the
    variance to stay). The fit then ends as SINDy's thresholded least squares does: terms whose
    RMS contribution ``|xi_f| rms(Theta_f)`` is below ``prune_tolerance`` times the output's
    standard deviation are dropped (by contribution, not raw magnitude: monomials have different
    scales), the kept support is refitted by least squares without penalty, and the two repeat
    until the support is stable. That removes the bias of the penalty and of the stochastic
    gates, and the tiny terms that L1 (and an L0 gate left open) would otherwise keep; the
    model's mask is then fixed, so ``coef_`` has exact zeros and ``predict`` and the equations
    are the same function. Fitting is deterministic for a given ``random_state`` and leaves
    torch's global random state untouched.

    Args:
        degree: Maximum total degree of the monomials, >= 0.
        sparsity: ``"l0"``, ``"l1"`` or ``"none"``.
        l0_penalty: Weight of the expected L0 norm, >= 0.
        l1_penalty: Weight of ``||Xi||_1``, >= 0.
        include_bias: Whether the library has the constant feature.
        input_names: Names of the columns of ``X`` (default ``x1..``).
        output_names: Names of the columns of ``Y`` (default ``y1..``).
        lr: Adam learning rate, > 0.
        max_iter: Number of full-batch Adam steps on the penalised objective, >= 1.
        prune_tolerance: Smallest RMS contribution of a kept term, relative to the output's
            standard deviation, >= 0 (0: no pruning, only the least-squares refit).
        random_state: Seed of the initial coefficients and the gate samples.

    Attributes:
        coef_: ``(n_features, n_outputs)`` test-time coefficients.
        feature_names_: Names of the library's columns.
        model_: The fitted ``SparseDictionary`` (eval mode, float64).
    """

    def __init__(
        self,
        degree: int = 3,
        sparsity: str = "l0",
        l0_penalty: float = 3e-3,
        l1_penalty: float = 1e-3,
        include_bias: bool = True,
        input_names: Sequence[str] | None = None,
        output_names: Sequence[str] | None = None,
        lr: float = 3e-2,
        max_iter: int = 3000,
        prune_tolerance: float = 0.01,
        random_state: int = 0,
    ) -> None:
        if sparsity not in SPARSITIES:
            raise ValueError(f"sparsity must be one of {SPARSITIES}, got {sparsity!r}")
        self.degree = check_int("degree", degree, 0)
        self.sparsity = sparsity
        self.l0_penalty = check_number("l0_penalty", l0_penalty)
        self.l1_penalty = check_number("l1_penalty", l1_penalty)
        self.include_bias = bool(include_bias)
        self.input_names = None if input_names is None else list(input_names)
        self.output_names = None if output_names is None else list(output_names)
        self.lr = check_number("lr", lr, positive=True)
        self.max_iter = check_int("max_iter", max_iter, 1)
        self.prune_tolerance = check_number("prune_tolerance", prune_tolerance)
        self.random_state = check_int("random_state", random_state, 0)

    def get_params(self) -> dict[str, Any]:
        """Constructor arguments (JSON-serialisable), as in scikit-learn."""
        return {name: getattr(self, name) for name in inspect.signature(type(self)).parameters}

    def _new_model(self, n_inputs: int, n_outputs: int) -> SparseDictionary:
        library = PolynomialLibrary(n_inputs, self.degree, self.input_names, self.include_bias)
        if self.output_names is not None and len(self.output_names) != n_outputs:
            raise ValueError(
                f"output_names must have one entry per column of Y ({n_outputs}), "
                f"got {len(self.output_names)}"
            )
        model = SparseDictionary(
            library, n_outputs, self.sparsity, self.l0_penalty, self.l1_penalty
        )
        return model.double()

    def _set_model(self, model: SparseDictionary, y_1d: bool) -> SparsePolynomialRegressor:
        self.model_ = model.eval()
        self.coef_ = model.coefficients().numpy()
        self.feature_names_ = model.library.feature_names()
        self.y_1d_ = y_1d
        return self

    def fit(self, X: Any, Y: Any) -> SparsePolynomialRegressor:
        """Fit the coefficients and gates.

        Args:
            X: ``(n_samples, n_inputs)`` array-like.
            Y: ``(n_samples,)`` or ``(n_samples, n_outputs)`` array-like.

        Returns:
            ``self``.
        """
        x = _as_float_array("X", X, (2,))
        y = _as_float_array("Y", Y, (1, 2))
        if len(x) != len(y):
            raise ValueError(f"X and Y must have the same number of rows, got {len(x)}, {len(y)}")
        y_1d = y.ndim == 1
        y = y.reshape(len(y), -1)
        x_t, y_t = torch.from_numpy(x), torch.from_numpy(y)
        variance = y_t.var(dim=0, correction=0)
        scale = torch.where(variance > 0, variance, torch.ones_like(variance)) * y.shape[1]

        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.random_state)
            model = self._new_model(x.shape[1], y.shape[1]).train()

            def data_loss() -> torch.Tensor:
                return ((model(x_t) - y_t).square().mean(dim=0) / scale).sum()

            _adam(
                model.parameters(),
                self.lr,
                self.max_iter,
                lambda: data_loss() + model.regularization_loss(),
            )
        model.eval()
        with torch.no_grad():
            theta = model.library(x_t).numpy()
        self._prune_and_refit(model, theta, y)
        return self._set_model(model, y_1d)

    def _prune_and_refit(self, model: SparseDictionary, theta: np.ndarray, y: np.ndarray) -> None:
        """Drop the terms below ``prune_tolerance`` (by contribution), refit the rest by least
        squares, repeat until the support is stable; then fix the model's mask."""
        coef = thresholded_least_squares(
            theta, y, self.prune_tolerance, coef=model.coefficients().numpy()
        )
        keep = coef != 0
        model.fix_mask(torch.from_numpy(keep))
        with torch.no_grad():
            model.xi.copy_(torch.from_numpy(coef))

    def _check_fitted(self) -> None:
        if not hasattr(self, "model_"):
            raise ValueError("this SparsePolynomialRegressor is not fitted yet; call fit(X, Y)")

    def predict(self, X: Any) -> np.ndarray:
        """``Theta(X) coef_``: ``(n_samples, n_outputs)``, ``(n_samples,)`` if fitted on 1-D Y."""
        self._check_fitted()
        x = torch.from_numpy(_as_float_array("X", X, (2,)))
        with torch.no_grad():
            out = (self.model_.library(x) @ torch.from_numpy(self.coef_)).numpy()
        return out[:, 0] if self.y_1d_ else out

    def equations(
        self, precision: int = 3, physical: Mapping[str, float] | None = None
    ) -> Equations:
        """The fitted laws ``y_j = sum_f coef_[f, j] Theta_f(x)`` (see ``build_equations``)."""
        self._check_fitted()
        names = self.output_names or [f"y{j + 1}" for j in range(self.coef_.shape[1])]
        return build_equations(
            self.model_.library,
            self.coef_,
            names,
            squash=False,
            physical=physical,
            precision=precision,
        )
