"""Least squares, pseudo-inverses and singular values that always return.

LAPACK's divide-and-conquer SVD (behind ``numpy.linalg.lstsq``, ``pinv`` and
``svd``) can stop with "SVD did not converge" on badly scaled matrices, such as
a fit's Jacobian whose columns differ by twenty decades next to a fold. A
calibration candidate must not be lost to that: each routine here tries
numpy's driver, then LAPACK's QR-based or one-sided drivers (``gelsy``,
``gesvd``), then a Tikhonov-regularised normal equation. Non-finite entries are
not repaired: they are the caller's to report.
"""

from __future__ import annotations

import numpy as np
from scipy import linalg as scipy_linalg

REGULARISATION = 1e-12  # the last resort's ridge, relative to the mean diagonal of A^T A


def lstsq(A: np.ndarray, b: np.ndarray, rcond: float | None = None) -> np.ndarray:
    """The least-squares solution x of A x = b (directions below ``rcond`` of the largest singular value
    left at zero where the driver can)."""
    try:
        return np.linalg.lstsq(A, b, rcond=rcond)[0]
    except np.linalg.LinAlgError:
        pass
    try:
        return scipy_linalg.lstsq(A, b, cond=rcond, lapack_driver="gelsy", check_finite=False)[0]
    except (np.linalg.LinAlgError, ValueError):
        pass
    return _ridge(A.T @ A, A.T @ b)


def pinv(M: np.ndarray) -> np.ndarray:
    """The Moore-Penrose pseudo-inverse of M."""
    try:
        return np.linalg.pinv(M)
    except np.linalg.LinAlgError:
        pass
    try:
        U, s, Vt = scipy_linalg.svd(M, full_matrices=False, lapack_driver="gesvd", check_finite=False)
    except (np.linalg.LinAlgError, ValueError):
        return _ridge(M.T @ M, M.T)
    cutoff = max(M.shape) * np.finfo(float).eps * (s[0] if s.size else 0.0)
    inverse = np.divide(1.0, s, out=np.zeros_like(s), where=s > cutoff)
    return (Vt.T * inverse) @ U.T


def svd(M: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The thin singular value decomposition U, s, Vt of M."""
    try:
        return np.linalg.svd(M, full_matrices=False)
    except np.linalg.LinAlgError:
        return scipy_linalg.svd(M, full_matrices=False, lapack_driver="gesvd", check_finite=False)


def singular_values(M: np.ndarray) -> np.ndarray:
    """The singular values of M, largest first."""
    try:
        return np.linalg.svd(M, compute_uv=False)
    except np.linalg.LinAlgError:
        pass
    try:
        return scipy_linalg.svd(M, compute_uv=False, lapack_driver="gesvd", check_finite=False)
    except (np.linalg.LinAlgError, ValueError):
        return np.sqrt(np.maximum(np.sort(np.linalg.eigvalsh(M.T @ M))[::-1], 0.0))


def _ridge(normal: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve (N + lambda I) x = rhs with a ridge lambda small against N's diagonal."""
    size = normal.shape[0]
    ridge = REGULARISATION * max(float(np.trace(normal)) / max(size, 1), np.finfo(float).tiny)
    return np.linalg.solve(normal + ridge * np.eye(size), rhs)
