"""The losses of a fit over normalised residual blocks (``analysis.calibration`` docstring), and what keeps
them finite and differentiable where the model fails or snaps."""

from __future__ import annotations

import numpy as np

LOSSES = ("distance", "least_squares", "robust")
_DISTANCE_SMOOTHING = 1e-3  # keeps |e| differentiable at e = 0 (normalised units: noise levels)
DISTANCE_LOSS_SCALE = 0.01  # soft_l1 scale of the distance loss, in noise levels


def loss_value(blocks: np.ndarray, loss: str) -> float:
    """The loss of normalised residual blocks (B, 3) (module docstring; the robust scale is one noise level)."""
    d = np.linalg.norm(blocks, axis=1)
    if loss == "distance":
        return float(d.sum())
    if loss == "least_squares":
        return float(np.sum(d**2))
    return float(np.sum(2 * (np.sqrt(1 + d**2) - 1)))


def _distances(e: np.ndarray) -> np.ndarray:
    return np.sqrt(np.sum(e**2, axis=1) + _DISTANCE_SMOOTHING**2)


def loss_residuals(e: np.ndarray, loss: str) -> np.ndarray:
    """The residuals scipy's least_squares robustifies into the loss.

    The distance sum is soft_l1 on |e| at a scale far below any error:
    soft_l1 is 2 s^2 (sqrt(1 + (d/s)^2) - 1), which is 2 s d for d >> s; scipy
    reweights its Gauss-Newton steps for it, which converges where a plain
    square-root residual does not.
    """
    if loss == "least_squares":
        return e.ravel()
    return _distances(e)


def loss_jacobian(e: np.ndarray, de: np.ndarray, loss: str) -> np.ndarray:
    """Chain rule from the blocks' Jacobian ``de`` (B, 3, X)."""
    if loss == "least_squares":
        return de.reshape(-1, de.shape[-1])
    d = _distances(e)
    return np.einsum("mi,mix->mx", e, de) / d[:, None]


FAILED_SOLVE_RESIDUAL = 1e3  # noise levels: the residual of a point whose model solve failed


def jump_free_difference(forward: np.ndarray, backward: np.ndarray) -> np.ndarray:
    """Per block (B, 3): the central difference where the one-sided ones agree, else the smaller of them.

    >>> forward, backward = np.array([[1.0, 0, 0], [5e5, 0, 0]]), np.array([[1.2, 0, 0], [0.8, 0, 0]])
    >>> jump_free_difference(forward, backward)[:, 0].tolist()   # the second block's forward step crossed a jump
    [1.1, 0.8]
    """
    size_f, size_b = np.linalg.norm(forward, axis=-1), np.linalg.norm(backward, axis=-1)
    agree = np.linalg.norm(forward - backward, axis=-1) <= 0.5 * np.maximum(size_f, size_b)
    smaller = np.where((size_f <= size_b)[..., None], forward, backward)
    return np.where(agree[..., None], 0.5 * (forward + backward), smaller)


def finite_blocks(blocks: np.ndarray) -> np.ndarray:
    return np.nan_to_num(blocks, nan=FAILED_SOLVE_RESIDUAL, posinf=FAILED_SOLVE_RESIDUAL, neginf=-FAILED_SOLVE_RESIDUAL)

