"""What SE(2) and SE(3) share: homogeneous matrices ``[[R, p], [0, 1]]`` with ``R`` of size ``k``."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .base import Array


def rigid_inverse(g: ArrayLike) -> Array:
    """``[[R^T, -R^T p], [0, 1]]``: exact, unlike a matrix inverse."""
    g = np.asarray(g, dtype=float)
    k = g.shape[-1] - 1
    Rt = np.swapaxes(g[..., :k, :k], -1, -2)
    out = np.zeros_like(g)
    out[..., :k, :k] = Rt
    out[..., :k, k] = -np.einsum("...ij,...j->...i", Rt, g[..., :k, k])
    out[..., k, k] = 1.0
    return out


def rigid_constraint_error(g: ArrayLike) -> Array:
    """Frobenius norm of ``R^T R - I``, or the last row's deviation from ``(0, ..., 0, 1)`` if larger."""
    g = np.asarray(g, dtype=float)
    k = g.shape[-1] - 1
    R = g[..., :k, :k]
    orth = np.linalg.norm(np.swapaxes(R, -1, -2) @ R - np.eye(k), axis=(-2, -1))
    last = np.zeros(k + 1)
    last[k] = 1.0
    return np.maximum(orth, np.max(np.abs(g[..., k, :] - last), axis=-1))
