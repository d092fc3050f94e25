"""Compiled damped-least-squares IK for serial revolute chains (numba), used for the Sawyer.

One problem is one (pose, seed) pair; problems are independent, so they run in parallel over
the machine's cores: `solve_dls_rows` releases the GIL, and the caller runs row ranges on
threads, as the UR's analytic IK does (a `prange` kernel cost 24 s of the first compile). Each
iterates FK + geometric Jacobian + a 6x6 damped solve, projects into the joint limits, and gives
up early on restarts that are clearly not converging.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hap_gym.kinematics.linalg import mm3, rodrigues


@njit(cache=True)
def _fk_jac(placements, axes, tool, q, R, p, J, with_jac):
    """Tool pose (R, p) and Jacobian J (6, dof) of configuration q, written in place."""
    dof = len(q)
    for a in range(3):
        p[a] = 0.0
        for b in range(3):
            R[a, b] = 1.0 if a == b else 0.0
    Rj = np.empty((3, 3))
    tmp = np.empty((3, 3))
    zs = np.empty((dof, 3))
    ps = np.empty((dof, 3))
    for j in range(dof):
        P = placements[j]
        for a in range(3):
            p[a] += R[a, 0] * P[0, 3] + R[a, 1] * P[1, 3] + R[a, 2] * P[2, 3]
        mm3(R, P[:3, :3], tmp)
        k = axes[j]
        for a in range(3):
            zs[j, a] = tmp[a, 0] * k[0] + tmp[a, 1] * k[1] + tmp[a, 2] * k[2]
            ps[j, a] = p[a]
        rodrigues(k, q[j], Rj)
        mm3(tmp, Rj, R)
    for a in range(3):
        p[a] += R[a, 0] * tool[0, 3] + R[a, 1] * tool[1, 3] + R[a, 2] * tool[2, 3]
    mm3(R, tool[:3, :3], tmp)
    R[:, :] = tmp
    if with_jac:
        for j in range(dof):
            r0, r1, r2 = p[0] - ps[j, 0], p[1] - ps[j, 1], p[2] - ps[j, 2]
            z0, z1, z2 = zs[j, 0], zs[j, 1], zs[j, 2]
            J[0, j] = z1 * r2 - z2 * r1
            J[1, j] = z2 * r0 - z0 * r2
            J[2, j] = z0 * r1 - z1 * r0
            J[3, j] = z0
            J[4, j] = z1
            J[5, j] = z2


@njit(cache=True)
def _damped_step(J, e, lam2, A, y, dq):
    """dq = J^T (J J^T + lam2 I)^-1 e via an in-place Cholesky of the 6x6 matrix."""
    dof = J.shape[1]
    for a in range(6):
        for b in range(a + 1):
            acc = 0.0
            for j in range(dof):
                acc += J[a, j] * J[b, j]
            A[a, b] = acc + (lam2 if a == b else 0.0)
    for a in range(6):
        for b in range(a + 1):
            acc = A[a, b]
            for k in range(b):
                acc -= A[a, k] * A[b, k]
            if a == b:
                A[a, a] = np.sqrt(max(acc, 1e-300))
            else:
                A[a, b] = acc / A[b, b]
    for a in range(6):
        acc = e[a]
        for k in range(a):
            acc -= A[a, k] * y[k]
        y[a] = acc / A[a, a]
    for a in range(5, -1, -1):
        acc = y[a]
        for k in range(a + 1, 6):
            acc -= A[k, a] * y[k]
        y[a] = acc / A[a, a]
    for j in range(dof):
        acc = 0.0
        for a in range(6):
            acc += J[a, j] * y[a]
        dq[j] = acc


@njit(cache=True)
def _pose_err(R, p, Rg, pg, e):
    e[0] = pg[0] - p[0]
    e[1] = pg[1] - p[1]
    e[2] = pg[2] - p[2]
    E = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            E[a, b] = Rg[a, 0] * R[b, 0] + Rg[a, 1] * R[b, 1] + Rg[a, 2] * R[b, 2]
    w0 = E[2, 1] - E[1, 2]
    w1 = E[0, 2] - E[2, 0]
    w2 = E[1, 0] - E[0, 1]
    s = 0.5 * np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    c = 0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0)
    ang = np.arctan2(s, c)
    f = ang / (2.0 * s) if s > 1e-9 else 0.5
    e[3] = w0 * f
    e[4] = w1 * f
    e[5] = w2 * f


@njit(cache=True, nogil=True)
def solve_dls_rows(
    placements, axes, tool, seeds, targets, lower, upper, iterations, tol_pos, tol_rot,
    lo, hi, Q, ok,
):  # fmt: skip
    """Problems lo..hi-1 of all (target, seed) pairs (problem idx: target idx // S, seed
    idx % S): writes Q[idx] (dof,) and the converged flag ok[idx]."""
    S, dof = seeds.shape[0], seeds.shape[1]
    lam2 = 1e-4
    for idx in range(lo, hi):
        t = idx // S
        q = seeds[idx % S].copy()
        Rg = targets[t, :3, :3].copy()
        pg = targets[t, :3, 3].copy()
        R = np.empty((3, 3))
        p = np.empty(3)
        J = np.empty((6, dof))
        e = np.empty(6)
        A = np.empty((6, 6))
        y = np.empty(6)
        dq = np.empty(dof)
        for it in range(iterations):
            _fk_jac(placements, axes, tool, q, R, p, J, True)
            _pose_err(R, p, Rg, pg, e)
            err = np.sqrt(np.sum(e * e))
            if err < 1e-10:
                break
            if it >= 8 and err > (0.5 if it < 20 else 0.02):
                break
            _damped_step(J, e, lam2, A, y, dq)
            m = np.max(np.abs(dq))
            scale = 0.5 / m if m > 0.5 else 1.0
            for j in range(dof):
                v = q[j] + dq[j] * scale
                q[j] = min(max(v, lower[j]), upper[j])
        _fk_jac(placements, axes, tool, q, R, p, J, False)
        dp = np.sqrt(np.sum((p - pg) ** 2))
        chord = np.sqrt(np.sum((R - Rg) ** 2)) / (2.0 * np.sqrt(2.0))
        ang = 2.0 * np.arcsin(min(chord, 1.0))
        Q[idx] = q
        ok[idx] = dp < tol_pos and ang < tol_rot
