"""Roots of the closed loop's characteristic polynomials, resolved in double precision.

The structured spectrum of a centralized law (:meth:`~nashseek.SeekingLaw.structured_spectrum`)
is the union of the roots of the velocity estimate's characteristic polynomials. Each root
is resolved to a small coefficient-wise backward error, and its real part (on which
stability depends) to what double precision can tell; otherwise
:class:`~nashseek.errors.PrecisionError` says why not.
"""

from __future__ import annotations

import numpy as np

from ..errors import PrecisionError

__all__ = ["polynomial_roots", "backward_errors", "ROOT_BACKWARD_ERROR"]


def polynomial_roots(coeffs: np.ndarray) -> np.ndarray:
    """All roots of each row of ``coeffs`` (monic, highest degree first), flattened.

    Quadratics use the closed form; higher degrees the companion matrix.
    """
    coeffs = np.atleast_2d(np.asarray(coeffs, dtype=complex))
    if not np.all(np.isfinite(coeffs)):
        raise PrecisionError(
            "the characteristic polynomial's coefficients overflow double precision: the "
            "gains are too large (their products exceed about 1.8e308)"
        )
    coeffs = coeffs / coeffs[:, :1]
    degree = coeffs.shape[1] - 1
    if degree == 1:
        return -coeffs[:, 1]
    if degree == 2:
        # the stable form: the larger root by the sign-matched formula, the
        # smaller from the product of the roots (no cancellation for huge gains)
        b, c = coeffs[:, 1], coeffs[:, 2]
        scale = np.maximum(np.maximum(np.abs(b), np.sqrt(np.abs(c))), 1e-300)  # no overflow
        bs = b / scale
        d = np.sqrt(bs * bs - 4 * (c / scale) / scale + 0j)
        d = np.where((np.conj(bs) * d).real >= 0, d, -d)
        q = -scale * (bs + d) / 2
        safe = np.where(q == 0, 1.0, q)
        small = np.where(q == 0, 0.0, c / safe)
        return np.concatenate([q, small])
    return np.concatenate([_roots_resolved(row) for row in coeffs])


#: Largest coefficient-wise backward error accepted for a computed root.
ROOT_BACKWARD_ERROR = 1e-8


def _companion_roots(row: np.ndarray) -> np.ndarray:
    """Roots of one monic row (highest degree first) as companion eigenvalues."""
    degree = row.size - 1
    comp = np.zeros((degree, degree), dtype=complex)
    comp[0, :] = -row[1:]
    comp[np.arange(1, degree), np.arange(degree - 1)] = 1.0
    return np.linalg.eigvals(comp)


def backward_errors(row: np.ndarray, roots: np.ndarray) -> np.ndarray:
    """Coefficient-wise backward error ``|p(r)| / Σ_k |a_k| |r|^k`` of each root.

    Evaluated with the terms scaled by the largest one (in logarithms), so that
    neither huge roots nor huge coefficients overflow. A root with a small
    backward error is an exact root of ``p`` with every coefficient changed by
    at most that relative amount.
    """
    row = np.asarray(row, dtype=complex)
    degree = row.size - 1
    powers = np.arange(degree, -1, -1)  # of the coefficients, highest first
    roots = np.asarray(roots, dtype=complex)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        log_r = np.where(powers == 0, 0.0, powers * np.log(np.abs(roots)))
        log_terms = np.log(np.abs(row)) + log_r
        phase = np.angle(row) + powers * np.angle(roots)
    log_terms = np.where(np.isnan(log_terms), -np.inf, log_terms)
    top = np.max(log_terms, axis=1, keepdims=True)
    scaled = np.exp(log_terms - top) * np.exp(1j * phase)
    return np.abs(scaled.sum(axis=1)) / np.abs(scaled).sum(axis=1)


def _roots_resolved(row: np.ndarray) -> np.ndarray:
    """The roots of one monic row, each resolved to a small backward error.

    Companion eigenvalues are accurate relative to the largest root only: with
    widely spread gains (a filter gain of 1e50 beside a game curvature of 1) the
    small roots are lost. The small roots of ``p`` are the large roots of the
    reversed polynomial, so both are solved and, for the split into the ``k``
    largest roots of ``p`` and the ``degree - k`` smallest of the reversed one
    (inverted), the split with the smallest worst backward error is kept. A
    root still not resolved raises :class:`~nashseek.errors.PrecisionError`.
    """
    degree = row.size - 1
    forward = _companion_roots(row)
    if row[-1] == 0:  # a root at zero: the reversed polynomial has lower degree
        candidates = [forward]
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            reversed_roots = 1.0 / _companion_roots(row[::-1] / row[-1])
        big = forward[np.argsort(-np.abs(forward))]
        small = reversed_roots[np.argsort(np.abs(reversed_roots))]
        candidates = [np.concatenate([big[:k], small[: degree - k]]) for k in range(degree + 1)]
    worst = [float(np.nan_to_num(np.max(backward_errors(row, c)), nan=np.inf))
             for c in candidates]  # fmt: skip
    best = int(np.argmin(worst))
    if not worst[best] <= ROOT_BACKWARD_ERROR:
        raise PrecisionError(
            "the closed loop's characteristic polynomial cannot be solved in double precision "
            f"(its best computed roots leave a relative residual of {worst[best]:.1e}, more "
            f"than {ROOT_BACKWARD_ERROR:g}): its coefficients span about "
            f"{_decades(row)} orders of magnitude; reduce the largest gains"
        )
    return _resolve_real_parts(row, candidates[best])


#: A root's real part is resolved when it exceeds this many roundings of the root's size.
_REAL_PART_ROUNDINGS = 64


def _resolve_real_parts(row: np.ndarray, roots: np.ndarray) -> np.ndarray:
    """The roots with every real part resolved, or :class:`PrecisionError`.

    A small backward error gives each root to about ``eps |r|``: for a fast
    lightly damped pair (``|r| = 1e90`` with a real part of order 1) the real
    part, the only thing stability depends on, is then lost. One unresolved
    root, or one unresolved conjugate pair of a real polynomial, is recovered
    from the sum of the roots (``Σ r = -a_1``); any other unresolved root means
    double precision cannot say whether the loop is stable.
    """
    eps = np.finfo(float).eps
    roots = roots.copy()
    lost = np.abs(roots.real) <= _REAL_PART_ROUNDINGS * eps * np.abs(roots)
    if not lost.any():
        return roots
    idx = np.flatnonzero(lost)
    real_row = bool(np.all(np.abs(row.imag) <= eps * np.abs(row)))
    pair = (
        idx.size == 2
        and real_row
        and abs(roots[idx[0]] - np.conj(roots[idx[1]])) <= 1e-8 * abs(roots[idx[0]])
    )
    if idx.size == 1 or pair:
        others = roots[~lost]
        total = -row[1] - others.sum()  # the lost roots' sum
        uncertainty = _REAL_PART_ROUNDINGS * eps * (abs(row[1]) + np.abs(others).sum())
        real_part = total.real / idx.size
        if abs(real_part) > uncertainty:
            roots[idx] = real_part + 1j * roots[idx].imag
            return roots
    worst = idx[np.argmax(np.abs(roots[idx]))]
    raise PrecisionError(
        "the closed loop's characteristic polynomial has a root of size "
        f"{abs(roots[worst]):.3g} whose real part, on which stability depends, is below what "
        "double precision resolves at that size: whether the loop is stable cannot be "
        "decided for these gains; reduce the largest gains"
    )


def _decades(row: np.ndarray) -> int:
    mags = np.abs(row[row != 0])
    return int(round(np.log10(mags.max() / mags.min())))
