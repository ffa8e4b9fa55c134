"""A fused, compiled CNAB2 solver step for PDEs with a polynomial flux (KS, Burgers, Allen-Cahn).

The torch path of :class:`~sparsepolicy.envs.solvers.CNAB2` spends most of its time in per-op
overhead and in complex elementwise kernels on small arrays. This kernel does a whole solver
step (all sub-steps) in one call: the batch is the innermost, contiguous axis ("lanes"), so
every butterfly of the hand-written real FFT and every update is a loop over lanes that LLVM
vectorises, and chunks of lanes run in parallel threads. Each lane sees the same sequence of
IEEE operations whatever the batch (no fast-math), so a row's result does not depend on the
batch it is computed in.

The flux is a polynomial of degree <= 3 given by its coefficients, ``flux(y) = c0 + c1 y +
c2 y^2 + c3 y^3`` (evaluated by Horner's rule; ``y^2`` is exactly ``y * y``), which covers
``y^2`` (KS, Burgers, KdV), ``y - y^3`` (Allen-Cahn) and ``y (1 - y)`` (Fisher-KPP). The
coefficients of the linear part are per mode, shared by all lanes (``(M + 1, 1)``) or one
column per lane (``(M + 1, B)``) when the linear symbol depends on the parameter.

Real FFT of even length ``N`` through a complex FFT of length ``M = N / 2`` (``M`` a power of 2):
``z_j = y_2j + i y_2j+1``, ``Z = FFT_M(z)``, ``X_k = E_k + exp(-2 pi i k / N) O_k`` with
``E_k = (Z_k + conj Z_-k) / 2`` and ``O_k = (Z_k - conj Z_-k) / 2i``; the inverse undoes it.
"""

from __future__ import annotations

import numpy as np
from numba import config, njit, prange, set_num_threads

__all__ = ["LANES", "MAX_FLUX_DEGREE", "actuation_sum", "cnab2_polynomial_step", "rfft_plan"]

#: Lanes (batch rows) per parallel chunk: wide enough to vectorise, small enough for L1/L2.
LANES = 32
#: Highest power of ``y`` in a flux the kernel evaluates.
MAX_FLUX_DEGREE = 3
_NO_MULTIPLIER = np.zeros((0, 0))


def rfft_plan(n_points: int) -> tuple[np.ndarray, ...]:
    """Tables for the length-``n_points`` real FFT: bit reversal, twiddles, half-shift phases."""
    m = n_points // 2
    if n_points < 4 or m & (m - 1):
        raise ValueError(f"the fused kernel needs n_points = 2 * 2^p >= 4; got {n_points}")
    bits = m.bit_length() - 1
    reverse = np.array([int(f"{j:0{bits}b}"[::-1], 2) if bits else 0 for j in range(m)])
    angle = -2.0 * np.pi * np.arange(m // 2) / m
    half = -2.0 * np.pi * np.arange(m + 1) / n_points
    return reverse, np.cos(angle), np.sin(angle), np.cos(half), np.sin(half)


@njit(cache=True)
def _fft(re, im, reverse, wr, wi, sign):
    """In-place complex FFT along axis 0 of ``(M, lanes)``; ``sign = -1`` forward, ``+1`` inverse
    (unnormalised)."""
    m, lanes = re.shape
    for j in range(m):
        r = reverse[j]
        if r > j:
            for b in range(lanes):
                re[j, b], re[r, b] = re[r, b], re[j, b]
                im[j, b], im[r, b] = im[r, b], im[j, b]
    size = 2
    while size <= m:
        half = size // 2
        stride = m // size
        for start in range(0, m, size):
            for j in range(half):
                c = wr[j * stride]
                s = wi[j * stride] if sign < 0 else -wi[j * stride]
                p, q = start + j, start + j + half
                for b in range(lanes):
                    tr = c * re[q, b] - s * im[q, b]
                    ti = c * im[q, b] + s * re[q, b]
                    re[q, b] = re[p, b] - tr
                    im[q, b] = im[p, b] - ti
                    re[p, b] = re[p, b] + tr
                    im[p, b] = im[p, b] + ti
        size *= 2


@njit(cache=True)
def _spectrum_to_z(Xr, Xi, zr, zi, hr, hi):
    """Pack a real signal's spectrum ``X (M + 1, lanes)`` into ``Z (M, lanes)`` for an inverse
    complex FFT of length ``M`` (then ``y_2j = Re z_j / M``, ``y_2j+1 = Im z_j / M``)."""
    m, lanes = zr.shape
    for b in range(lanes):
        # k = 0 pairs the mean with the Nyquist coefficient, both real for a real signal.
        zr[0, b] = 0.5 * (Xr[0, b] + Xr[m, b])
        zi[0, b] = 0.5 * (Xr[0, b] - Xr[m, b])
    for k in range(1, m):
        c, s = hr[k], hi[k]
        for b in range(lanes):
            ar, ai = Xr[k, b], Xi[k, b]
            cr, ci = Xr[m - k, b], -Xi[m - k, b]  # conj X_{M-k}
            er, ei = 0.5 * (ar + cr), 0.5 * (ai + ci)
            dr, di = 0.5 * (ar - cr), 0.5 * (ai - ci)
            # O_k = (X_k - conj X_{M-k}) exp(+2 pi i k / N) / 2;  Z_k = E_k + i O_k
            zr[k, b] = er - (di * c - dr * s)
            zi[k, b] = ei + (dr * c + di * s)


@njit(cache=True)
def _flux_scaled(zr, zi, scale, c, w):
    """``z <- f(Re z * scale) + i f(Im z * scale)``: from ``M y`` packed to ``f(y)`` packed,
    ``f(u) = c0 + u (c1 + u (c2 + u c3))``, plus ``w u`` where a multiplier ``w (N, lanes)``
    is given (a bilinear actuation; ``(0, 0)`` for none)."""
    m, lanes = zr.shape
    c0, c1, c2, c3 = c[0], c[1], c[2], c[3]
    if w.shape[0] == 0:
        for j in range(m):
            for b in range(lanes):
                u = zr[j, b] * scale  # y_2j
                v = zi[j, b] * scale  # y_2j+1
                zr[j, b] = c0 + u * (c1 + u * (c2 + u * c3))
                zi[j, b] = c0 + v * (c1 + v * (c2 + v * c3))
        return
    for j in range(m):
        for b in range(lanes):
            u = zr[j, b] * scale
            v = zi[j, b] * scale
            zr[j, b] = c0 + u * (c1 + u * (c2 + u * c3)) + w[2 * j, b] * u
            zi[j, b] = c0 + v * (c1 + v * (c2 + v * c3)) + w[2 * j + 1, b] * v


@njit(cache=True)
def _unpack_and_update(zr, zi, xr, xi, pr, pi, cr, ci, A, BGr, BGi, hr, hi, w):
    """Unpack ``F = F[f(y)]`` from ``Z`` and take the CNAB2 sub-step, in place.

    ``X <- A X + BG (F + w (F - F_prev)) + C`` and ``F_prev <- F``; ``A``, ``BG`` per mode and
    lane ``(M + 1, lanes)``.
    """
    m, lanes = zr.shape
    for k in range(m + 1):
        kk = k % m
        nk = (m - k) % m
        c, sn = hr[k], hi[k]
        for b in range(lanes):
            a, gr, gi = A[k, b], BGr[k, b], BGi[k, b]
            # F_k = E_k + exp(-2 pi i k / N) O_k from Z = FFT(f(y_even) + i f(y_odd))
            ar, ai = zr[kk, b], zi[kk, b]
            qr, qi = zr[nk, b], -zi[nk, b]  # conj Z_{-k}
            er, ei = 0.5 * (ar + qr), 0.5 * (ai + qi)
            orr, oi = 0.5 * (ai - qi), -0.5 * (ar - qr)
            f_r = er + c * orr - sn * oi
            f_i = ei + c * oi + sn * orr
            nr = f_r + w * (f_r - pr[k, b])
            ni = f_i + w * (f_i - pi[k, b])
            xr[k, b] = a * xr[k, b] + (gr * nr - gi * ni) + cr[k, b]
            xi[k, b] = a * xi[k, b] + (gr * ni + gi * nr) + ci[k, b]
            pr[k, b] = f_r
            pi[k, b] = f_i


@njit(cache=True)
def _solver_step_chunk(xr, xi, fr_in, fi_in, A, Bf, BGr, BGi, flux, w, n_sub, y, plan):
    """One CNAB2 solver step of one chunk of lanes, in place (see ``cnab2_polynomial_step``;
    the coefficients here are per mode and lane).

    Per sub-step: inverse FFT of the packed spectrum gives ``M y`` in ``z``; the flux evaluated
    in place packs ``f(y)`` for the forward FFT; unpacking ``F[f(y)]`` is fused with the AB2
    update.
    """
    reverse, wr, wi, hr, hi = plan
    modes, lanes = xr.shape
    m = modes - 1
    scale = 1.0 / m
    cr = np.empty((modes, lanes))
    ci = np.empty((modes, lanes))
    for k in range(modes):
        for b in range(lanes):
            cr[k, b] = Bf[k, b] * fr_in[k, b]
            ci[k, b] = Bf[k, b] * fi_in[k, b]
    zr = np.empty((m, lanes))
    zi = np.empty((m, lanes))
    pr = np.zeros((modes, lanes))
    pi = np.zeros((modes, lanes))
    _spectrum_to_z(xr, xi, zr, zi, hr, hi)
    _fft(zr, zi, reverse, wr, wi, 1)
    for s in range(n_sub):
        _flux_scaled(zr, zi, scale, flux, w)
        _fft(zr, zi, reverse, wr, wi, -1)
        # AB2 as N + w (N - N_prev): w = 1/2, except w = 0 on the first sub-step, where the
        # history restarts (N^{-1} = N^0, the authors' scheme).
        _unpack_and_update(zr, zi, xr, xi, pr, pi, cr, ci, A, BGr, BGi, hr, hi, 0.5 if s else 0.0)
        _spectrum_to_z(xr, xi, zr, zi, hr, hi)
        _fft(zr, zi, reverse, wr, wi, 1)
    for j in range(m):
        for b in range(lanes):
            y[2 * j, b] = zr[j, b] * scale
            y[2 * j + 1, b] = zi[j, b] * scale


@njit(cache=True)
def _lanes(coefficient, lo, hi):
    """Columns ``lo:hi`` of a per-lane coefficient ``(M + 1, B)``, or a shared one ``(M + 1, 1)``
    repeated over them, as a contiguous ``(M + 1, hi - lo)`` block (so the update loops
    vectorise either way)."""
    out = np.empty((coefficient.shape[0], hi - lo))
    shared = coefficient.shape[1] == 1
    for k in range(coefficient.shape[0]):
        for b in range(hi - lo):
            out[k, b] = coefficient[k, 0] if shared else coefficient[k, lo + b]
    return out


@njit(cache=True)
def _chunk(Xr, Xi, Fr, Fi, A, Bf, BGr, BGi, flux, W, n_sub, y_out, plan, c):
    lo = c * LANES
    hi = min(Xr.shape[1], lo + LANES)
    xr = Xr[:, lo:hi].copy()
    xi = Xi[:, lo:hi].copy()
    y = np.empty((y_out.shape[0], hi - lo))
    _solver_step_chunk(
        xr,
        xi,
        Fr[:, lo:hi],
        Fi[:, lo:hi],
        _lanes(A, lo, hi),
        _lanes(Bf, lo, hi),
        _lanes(BGr, lo, hi),
        _lanes(BGi, lo, hi),
        flux,
        _lanes(W, lo, hi),
        n_sub,
        y,
        plan,
    )
    Xr[:, lo:hi] = xr
    Xi[:, lo:hi] = xi
    y_out[:, lo:hi] = y


@njit(cache=True)
def _serial(Xr, Xi, Fr, Fi, A, Bf, BGr, BGi, flux, W, n_sub, y_out, plan):
    for c in range((Xr.shape[1] + LANES - 1) // LANES):
        _chunk(Xr, Xi, Fr, Fi, A, Bf, BGr, BGi, flux, W, n_sub, y_out, plan, c)


@njit(parallel=True, cache=True)
def _parallel(Xr, Xi, Fr, Fi, A, Bf, BGr, BGi, flux, W, n_sub, y_out, plan):
    for c in prange((Xr.shape[1] + LANES - 1) // LANES):
        _chunk(Xr, Xi, Fr, Fi, A, Bf, BGr, BGi, flux, W, n_sub, y_out, plan, c)


def cnab2_polynomial_step(
    Xr, Xi, Fr, Fi, A, Bf, BGr, BGi, flux, n_sub, y_out, plan, num_threads=1, multiplier=None
):
    """One CNAB2 solver step, in place, for spectral states stored lanes-last.

    Args:
        Xr, Xi: Real and imaginary spectral states ``(M + 1, B)``, updated in place.
        Fr, Fi: Spectral forcing (rate) per lane, ``(M + 1, B)``, held over the step.
        A: ``(1 + h L / 2) / (1 - h L / 2)``, real, ``(M + 1, 1)`` (shared) or ``(M + 1, B)``.
        Bf: ``h / (1 - h L / 2)``, real, as ``A``.
        BGr, BGi: ``h / (1 - h L / 2) * G`` with ``N = G F[flux(y)]``, as ``A``.
        flux: The flux's polynomial coefficients ``(c0, c1, c2, c3)``, float64 ``(4,)``.
        multiplier: ``w (N, B)``, held over the step: the pointwise term is ``flux(y) + w y``
            (a bilinear actuation), or ``None``.
        n_sub: Number of sub-steps ``h = dt / n_sub``.
        y_out: Physical states at the end, ``(N, B)``, written.
        plan: :func:`rfft_plan` tables.
        num_threads: Threads over chunks of :data:`LANES` lanes. Threads only pay when every
            one has a core to itself: on a loaded machine a parallel region waits for its
            slowest thread, so the default is 1.
    """
    w = _NO_MULTIPLIER if multiplier is None else multiplier
    args = (Xr, Xi, Fr, Fi, A, Bf, BGr, BGi, flux, w, n_sub, y_out, plan)
    if num_threads > 1 and Xr.shape[1] > LANES:
        set_num_threads(min(num_threads, config.NUMBA_NUM_THREADS))
        _parallel(*args)
    else:
        _serial(*args)


@njit(cache=True)
def actuation_sum(amplitude, shapes):
    """``U (B, K) = amplitude (B, Na) @ shapes (Na, K)`` with a fixed summation order (shapes
    in Fourier space, complex, or physical, real).

    Compiled and summed actuator by actuator, so each row's result is independent of the
    batch (a BLAS matmul may change its summation order with the batch size).
    """
    batch, n_act = amplitude.shape
    modes = shapes.shape[1]
    out = np.zeros((batch, modes), dtype=shapes.dtype)
    for b in range(batch):
        for i in range(n_act):
            a = amplitude[b, i]
            for k in range(modes):
                out[b, k] += a * shapes[i, k]
    return out
