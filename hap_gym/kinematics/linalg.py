"""Small fixed-size linear algebra for compiled kernels (kinematics and geometry share it)."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def rodrigues(k, q, out):
    """out = the rotation of angle q about the unit axis k (Rodrigues' formula)."""
    s, c = np.sin(q), np.cos(q)
    v = 1.0 - c
    out[0, 0] = c + k[0] * k[0] * v
    out[0, 1] = k[0] * k[1] * v - k[2] * s
    out[0, 2] = k[0] * k[2] * v + k[1] * s
    out[1, 0] = k[1] * k[0] * v + k[2] * s
    out[1, 1] = c + k[1] * k[1] * v
    out[1, 2] = k[1] * k[2] * v - k[0] * s
    out[2, 0] = k[2] * k[0] * v - k[1] * s
    out[2, 1] = k[2] * k[1] * v + k[0] * s
    out[2, 2] = c + k[2] * k[2] * v


@njit(cache=True, inline="always")
def mm3(A, B, out):
    """out = A @ B for 3x3 (explicit loops: BLAS calls dominate at this size)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
