"""Compiled closed-form IK of the Universal Robots arms (numba), batched over poses.

Standard DH chain T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(α_i) with α = (π/2, 0, 0, π/2, −π/2, 0) and
a_1 = d_2 = d_3 = a_4 = a_5 = a_6 = 0, posed as the flange (tool0) in the DH base frame, the frame
`ur-analytic-ik` works in. Per pose: two shoulder angles q1 (the wrist centre lies in the plane
d4 from the base axis), two wrist angles q5 (z1 · flange z = cos q5), q6 from the flange's x and
y axes, then the planar 2R elbow (two q3) and q4 from the remaining rotation: up to 8 solutions,
each verified by forward kinematics. The DH lengths are identified from the robot's own
kinematic model (`dh_from_model`), so the solver answers for the URDF that is loaded.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_ALPHA = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])
_VERIFY_TOL = 1e-6  # m and rotation-matrix entries: a closed-form solution off by more is dropped


@njit(cache=True)
def _dh_fk(q, dh, out):
    """Flange pose (4x4) in the DH base frame; dh = (d1, a2, a3, d4, d5, d6)."""
    _dh_fk_cs(np.cos(q), np.sin(q), dh, out)


@njit(cache=True)
def _dh_fk_cs(cq, sq, dh, out):
    """`_dh_fk` from the joints' cosines and sines. α is ±π/2 or 0, so each Rx(α) is written
    out exactly."""
    d = (dh[0], 0.0, 0.0, dh[3], dh[4], dh[5])
    a = (0.0, dh[1], dh[2], 0.0, 0.0, 0.0)
    sa = (1.0, 0.0, 0.0, 1.0, -1.0, 0.0)  # sin α; cos α = 1 - |sin α|
    for i in range(4):
        for j in range(4):
            out[i, j] = 1.0 if i == j else 0.0
    for k in range(6):
        ct, st = cq[k], sq[k]
        ca = 1.0 - abs(sa[k])
        # A = [[ct, -st ca, st sa, a ct], [st, ct ca, -ct sa, a st], [0, sa, ca, d]]
        for i in range(3):
            r0, r1, r2, r3 = out[i, 0], out[i, 1], out[i, 2], out[i, 3]
            out[i, 0] = r0 * ct + r1 * st
            out[i, 1] = -r0 * st * ca + r1 * ct * ca + r2 * sa[k]
            out[i, 2] = r0 * st * sa[k] - r1 * ct * sa[k] + r2 * ca
            out[i, 3] = r0 * a[k] * ct + r1 * a[k] * st + r2 * d[k] + r3


@njit(cache=True, inline="always")
def _wrap(x):
    """x in [-π, π) (x within a few turns, as every angle here is)."""
    while x >= np.pi:
        x -= 2.0 * np.pi
    while x < -np.pi:
        x += 2.0 * np.pi
    return x


@njit(cache=True, inline="always")
def _seen(rows, k, q):
    """Does q equal one of rows[:k] after rounding every joint to 8 decimals (the rule of
    `hap_gym.kinematics.robot._dedupe_exact`)?"""
    for i in range(k):
        same = True
        for j in range(q.shape[0]):
            if np.rint(rows[i, j] * 1e8) != np.rint(q[j] * 1e8):
                same = False
                break
        if same:
            return True
    return False


@njit(cache=True, nogil=True)
def ur_ik(T, dh, out, count):
    """All closed-form solutions of the flange poses T (N, 4, 4) (DH base frame): out (N, 8, 6)
    gets count[n] verified, distinct (to 8 decimals) solutions of pose n, joints wrapped to
    [-π, π)."""
    d1, a2, a3, d4, d5, d6 = dh[0], dh[1], dh[2], dh[3], dh[4], dh[5]
    F = np.empty((4, 4))
    q = np.empty(6)
    cq = np.empty(6)
    sq = np.empty(6)
    for n in range(T.shape[0]):
        M = T[n]
        count[n] = 0
        nx, ny, nz = M[0, 0], M[1, 0], M[2, 0]
        ox, oy, oz = M[0, 1], M[1, 1], M[2, 1]
        ax, ay, az = M[0, 2], M[1, 2], M[2, 2]
        px, py, pz = M[0, 3], M[1, 3], M[2, 3]
        # wrist centre (frame 5 origin) lies d4 from the base axis, along z1 = (s1, -c1, 0)
        wx, wy = px - d6 * ax, py - d6 * ay
        r = math.sqrt(wx * wx + wy * wy)
        if r < abs(d4) or r < 1e-12:
            continue
        psi = math.atan2(wy, wx)
        phi = math.asin(min(1.0, d4 / r))
        for i1 in range(2):
            q1 = psi + np.pi - phi if i1 == 0 else psi + phi  # ur-analytic-ik's branch order
            s1, c1 = math.sin(q1), math.cos(q1)
            t5 = math.acos(min(1.0, max(-1.0, ax * s1 - ay * c1)))
            for i5 in range(2):
                q5 = t5 if i5 == 0 else -t5
                s5, c5s = math.sin(q5), math.cos(q5)
                if abs(s5) < 1e-12:
                    q6 = 0.0  # wrist singular: q6 and q4 only matter through their sum
                else:
                    q6 = math.atan2(-(ox * s1 - oy * c1) / s5, (nx * s1 - ny * c1) / s5)
                s6, c6 = math.sin(q6), math.cos(q6)
                # frame 4 in frame 1: T14 = inv(T01) T06 inv(T45 T56)
                # T46 = Rz(q5) Tz(d5) Rx(-π/2) Rz(q6) Tz(d6): rotation R46, origin p46
                R46_00, R46_01, R46_02 = c5s * c6, -c5s * s6, -s5
                R46_10, R46_11, R46_12 = s5 * c6, -s5 * s6, c5s
                R46_20, R46_21, R46_22 = -s6, -c6, 0.0
                p46_0, p46_1, p46_2 = -d6 * s5, d6 * c5s, d5
                # R06 R46^T and p04 = p06 - R04 p46
                R04_00 = nx * R46_00 + ox * R46_01 + ax * R46_02
                R04_10 = ny * R46_00 + oy * R46_01 + ay * R46_02
                R04_20 = nz * R46_00 + oz * R46_01 + az * R46_02
                R04_01 = nx * R46_10 + ox * R46_11 + ax * R46_12
                R04_11 = ny * R46_10 + oy * R46_11 + ay * R46_12
                R04_21 = nz * R46_10 + oz * R46_11 + az * R46_12
                R04_02 = nx * R46_20 + ox * R46_21 + ax * R46_22
                R04_12 = ny * R46_20 + oy * R46_21 + ay * R46_22
                R04_22 = nz * R46_20 + oz * R46_21 + az * R46_22
                p04x = px - (R04_00 * p46_0 + R04_01 * p46_1 + R04_02 * p46_2)
                p04y = py - (R04_10 * p46_0 + R04_11 * p46_1 + R04_12 * p46_2)
                p04z = pz - (R04_20 * p46_0 + R04_21 * p46_1 + R04_22 * p46_2)
                # inv(T01) with T01 = Rz(q1) Tz(d1) Rx(π/2): x1 = (c1, s1, 0), y1 = (0, 0, 1),
                # z1 = (s1, -c1, 0), origin (0, 0, d1)
                x = c1 * p04x + s1 * p04y
                y = p04z - d1
                # planar elbow: (x, y) = a2 (c2, s2) + a3 (c23, s23)
                c3 = (x * x + y * y - a2 * a2 - a3 * a3) / (2.0 * a2 * a3)
                if abs(c3) > 1.0 + 1e-9:
                    continue
                c3 = min(1.0, max(-1.0, c3))
                # rotation about z1 of frame 4's x axis: R14[:, 0] = (c234, s234, 0)
                rx0 = c1 * R04_00 + s1 * R04_10
                rx1 = R04_20
                q234 = math.atan2(rx1, rx0)
                t3 = math.acos(c3)
                gxy = math.atan2(y, x)
                r3 = math.sqrt(max(0.0, 1.0 - c3 * c3))
                for i3 in range(2):
                    q3 = t3 if i3 == 0 else -t3
                    s3 = r3 if i3 == 0 else -r3
                    q2 = gxy - math.atan2(a3 * s3, a2 + a3 * c3)
                    q4 = q234 - q2 - q3
                    q[0], q[1], q[2], q[3], q[4], q[5] = q1, q2, q3, q4, q5, q6
                    cq[0], cq[1], cq[2], cq[3], cq[4], cq[5] = c1, math.cos(q2), c3, 0.0, c5s, c6
                    sq[0], sq[1], sq[2], sq[3], sq[4], sq[5] = s1, math.sin(q2), s3, 0.0, s5, s6
                    cq[3], sq[3] = math.cos(q4), math.sin(q4)
                    _dh_fk_cs(cq, sq, dh, F)
                    err = 0.0
                    for i in range(3):
                        for j in range(4):
                            err = max(err, abs(F[i, j] - M[i, j]))
                    if err > _VERIFY_TOL:
                        continue
                    for j in range(6):
                        q[j] = _wrap(q[j])
                    if not _seen(out[n], count[n], q):
                        out[n, count[n]] = q
                        count[n] += 1


def dh_from_model(flange_dh) -> np.ndarray:
    """(d1, a2, a3, d4, d5, d6) of the standard UR DH chain reproducing `flange_dh(q)` (the
    flange pose in the DH base frame, from the robot's own model): the flange position is linear
    in the six lengths for fixed joint angles, so a least-squares fit on a few seeded random
    configurations recovers them exactly for a UR chain. Raises ValueError if the model is not
    one (orientation or position residual above 1e-9)."""
    rng = np.random.default_rng(0)
    rows, rhs = [], []
    Q = rng.uniform(-np.pi, np.pi, size=(8, 6))
    for q in Q:
        T = flange_dh(q)
        # position = Σ_k R_{0,k-1} (d_k z + a_k x R...): read the columns from unit-length chains
        cols = []
        for unit in np.eye(6):
            F = np.empty((4, 4))
            _dh_fk(q, unit, F)
            cols.append(F[:3, 3])
        rows.append(np.stack(cols, axis=1))
        rhs.append(T[:3, 3])
    A, b = np.concatenate(rows), np.concatenate(rhs)
    dh, *_ = np.linalg.lstsq(A, b, rcond=None)
    F = np.empty((4, 4))
    worst = 0.0
    for q in Q:
        _dh_fk(q, dh, F)
        worst = max(worst, float(np.abs(F - flange_dh(q)).max()))
    if worst > 1e-9:
        raise ValueError(f"not a UR kinematic chain (DH fit residual {worst:.2g})")
    return dh
