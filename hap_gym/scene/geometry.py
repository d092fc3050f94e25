"""Compiled collision geometry: the robot's and the scene's convex primitives, in numba.

The project's URDFs and scenes are built from spheres, cylinders and boxes only, so the same
shapes PyBullet holds (cylinders loaded as implicit cylinders there) can be queried without it,
batched over configurations. `GeometryModel` gives

- `distance_terms(Q, margin)`: signed distance and joint gradient of every robot-shape /
  obstacle-shape and checked self pair closer than `margin`, at every configuration of Q. This
  is what the trajectory optimiser linearises each iteration;
- `are_valid(Q)`: limits and collision-freeness, what sampling-based planning queries.

Separation distances are exact up to a relative tolerance of 1e-6: GJK on the shapes' closed-form
support functions, with the closest point of each simplex found by trying the affine projection
of every face that holds the newest vertex. For overlapping shapes (or closer than 1e-6) the
depth is the smallest overlap of the shapes' supports over a set of candidate axes (both shapes'
frame axes, the centre line, the radial directions of cylinders): an upper bound of the
penetration depth whose direction pushes the shapes apart. PyBullet stays the reference of
validity: every trajectory the motion pipeline returns is still checked by `World.are_valid`.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numba import njit

from hap_gym.kinematics.linalg import rodrigues
from hap_gym.util.threads import in_threads

SPHERE, CYLINDER, BOX = 0, 1, 2
_KINDS = {"sphere": SPHERE, "cylinder": CYLINDER, "box": BOX}
_MAX_ITER = 64
_GJK_REL = 1e-6
_TOUCH = 1e-6


# --- primitives -----------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _project(typ, par, R, t, x0, x1, x2):
    """Closest point of the shape (type, parameters, world rotation R, centre t) to x."""
    d0, d1, d2 = x0 - t[0], x1 - t[1], x2 - t[2]
    l0 = R[0, 0] * d0 + R[1, 0] * d1 + R[2, 0] * d2
    l1 = R[0, 1] * d0 + R[1, 1] * d1 + R[2, 1] * d2
    l2 = R[0, 2] * d0 + R[1, 2] * d1 + R[2, 2] * d2
    if typ == SPHERE:
        n = np.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
        if n > par[0]:
            s = par[0] / n
            l0, l1, l2 = l0 * s, l1 * s, l2 * s
    elif typ == CYLINDER:
        l2 = min(max(l2, -par[1]), par[1])
        rho = np.sqrt(l0 * l0 + l1 * l1)
        if rho > par[0]:
            s = par[0] / rho
            l0, l1 = l0 * s, l1 * s
    else:
        l0 = min(max(l0, -par[0]), par[0])
        l1 = min(max(l1, -par[1]), par[1])
        l2 = min(max(l2, -par[2]), par[2])
    return (
        t[0] + R[0, 0] * l0 + R[0, 1] * l1 + R[0, 2] * l2,
        t[1] + R[1, 0] * l0 + R[1, 1] * l1 + R[1, 2] * l2,
        t[2] + R[2, 0] * l0 + R[2, 1] * l1 + R[2, 2] * l2,
    )


@njit(cache=True, inline="always")
def _support(typ, par, R, t, n0, n1, n2):
    """(h, point): the support value max_x n·x of the shape and a point attaining it (n need
    not be a unit vector)."""
    if typ == SPHERE:
        nn = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        r = par[0] / nn if nn > 0 else 0.0
        p0, p1, p2 = t[0] + r * n0, t[1] + r * n1, t[2] + r * n2
        return p0 * n0 + p1 * n1 + p2 * n2, p0, p1, p2
    p0, p1, p2 = t[0], t[1], t[2]
    if typ == CYLINDER:
        a = R[0, 2] * n0 + R[1, 2] * n1 + R[2, 2] * n2
        sg = par[1] if a >= 0 else -par[1]
        p0 += sg * R[0, 2]
        p1 += sg * R[1, 2]
        p2 += sg * R[2, 2]
        r0, r1, r2 = n0 - a * R[0, 2], n1 - a * R[1, 2], n2 - a * R[2, 2]
        rn = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        if rn > 1e-12:
            s = par[0] / rn
            p0 += s * r0
            p1 += s * r1
            p2 += s * r2
    else:
        for i in range(3):
            a = R[0, i] * n0 + R[1, i] * n1 + R[2, i] * n2
            sg = par[i] if a >= 0 else -par[i]
            p0 += sg * R[0, i]
            p1 += sg * R[1, i]
            p2 += sg * R[2, i]
    return p0 * n0 + p1 * n1 + p2 * n2, p0, p1, p2


@njit(cache=True, inline="always")
def _overlap(ta, pa, Ra, ca, tb, pb, Rb, cb, n0, n1, n2, best, out):
    """Overlap of A and B along unit n (pointing from B to A); keeps the smallest in `out`."""
    hb, _, _, _ = _support(tb, pb, Rb, cb, n0, n1, n2)
    ha, x0, x1, x2 = _support(ta, pa, Ra, ca, -n0, -n1, -n2)
    o = hb + ha
    if o < best:
        out[0], out[1], out[2] = x0, x1, x2
        out[3], out[4], out[5] = x0 + o * n0, x1 + o * n1, x2 + o * n2
        out[6], out[7], out[8] = n0, n1, n2
        return o
    return best


@njit(cache=True, inline="always")
def _axis_pair(ta, pa, Ra, ca, tb, pb, Rb, cb, u0, u1, u2, best, out):
    n = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    if n < 1e-12:
        return best
    u0, u1, u2 = u0 / n, u1 / n, u2 / n
    best = _overlap(ta, pa, Ra, ca, tb, pb, Rb, cb, u0, u1, u2, best, out)
    return _overlap(ta, pa, Ra, ca, tb, pb, Rb, cb, -u0, -u1, -u2, best, out)


@njit(cache=True)
def _penetration(ta, pa, Ra, ca, tb, pb, Rb, cb, out):
    """Smallest support overlap over the candidate axes; writes witness points and normal.
    The axes are gathered first and tried in one loop: one inlined copy of the support
    functions instead of one per axis (numba's IR inlining of eleven call sites took 30 s of
    the first compile)."""
    axes = np.empty((9, 3))
    k = 0
    for i in range(3):
        axes[k, 0], axes[k, 1], axes[k, 2] = Rb[0, i], Rb[1, i], Rb[2, i]
        axes[k + 1, 0], axes[k + 1, 1], axes[k + 1, 2] = Ra[0, i], Ra[1, i], Ra[2, i]
        k += 2
    d0, d1, d2 = ca[0] - cb[0], ca[1] - cb[1], ca[2] - cb[2]
    axes[k, 0], axes[k, 1], axes[k, 2] = d0, d1, d2
    k += 1
    if tb == CYLINDER:  # radial direction of B's axis towards A's centre
        a = d0 * Rb[0, 2] + d1 * Rb[1, 2] + d2 * Rb[2, 2]
        axes[k, 0], axes[k, 1], axes[k, 2] = d0 - a * Rb[0, 2], d1 - a * Rb[1, 2], d2 - a * Rb[2, 2]
        k += 1
    if ta == CYLINDER:
        a = d0 * Ra[0, 2] + d1 * Ra[1, 2] + d2 * Ra[2, 2]
        axes[k, 0], axes[k, 1], axes[k, 2] = d0 - a * Ra[0, 2], d1 - a * Ra[1, 2], d2 - a * Ra[2, 2]
        k += 1
    best = np.inf
    for j in range(k):
        best = _axis_pair(
            ta, pa, Ra, ca, tb, pb, Rb, cb, axes[j, 0], axes[j, 1], axes[j, 2], best, out
        )
    return -best


@njit(cache=True)
def _closest_on_simplex(W, n, lam, idx):
    """Barycentric coordinates `lam` of the point of the simplex W[:n] closest to the origin.
    Every face holding the newest vertex W[n-1] (the only candidates in GJK) is tried by its
    affine projection; the smallest valid one wins. Returns its squared norm, or -1 if the
    origin lies inside a full tetrahedron."""
    best = np.inf
    last = n - 1
    p0 = W[last]
    for mask in range(1 << last):
        k = 0
        for i in range(last):
            if mask & (1 << i):
                idx[k] = i
                k += 1
        # Gram system of the directions d_a = W[idx[a]] - p0 (scalars: no temporaries)
        g00 = g01 = g02 = g11 = g12 = g22 = 0.0
        r0 = r1 = r2 = 0.0
        if k >= 1:
            i0 = idx[0]
            a0, a1, a2 = W[i0, 0] - p0[0], W[i0, 1] - p0[1], W[i0, 2] - p0[2]
            g00 = a0 * a0 + a1 * a1 + a2 * a2
            r0 = -(a0 * p0[0] + a1 * p0[1] + a2 * p0[2])
        if k >= 2:
            i1 = idx[1]
            b0, b1, b2 = W[i1, 0] - p0[0], W[i1, 1] - p0[1], W[i1, 2] - p0[2]
            g01 = a0 * b0 + a1 * b1 + a2 * b2
            g11 = b0 * b0 + b1 * b1 + b2 * b2
            r1 = -(b0 * p0[0] + b1 * p0[1] + b2 * p0[2])
        if k == 3:
            i2 = idx[2]
            c0, c1, c2 = W[i2, 0] - p0[0], W[i2, 1] - p0[1], W[i2, 2] - p0[2]
            g02 = a0 * c0 + a1 * c1 + a2 * c2
            g12 = b0 * c0 + b1 * c1 + b2 * c2
            g22 = c0 * c0 + c1 * c1 + c2 * c2
            r2 = -(c0 * p0[0] + c1 * p0[1] + c2 * p0[2])
        m0 = m1 = m2 = 0.0
        if k == 1:
            if g00 < 1e-24:
                continue
            m0 = r0 / g00
        elif k == 2:
            det = g00 * g11 - g01 * g01
            if det <= 1e-12 * g00 * g11:
                continue
            m0 = (r0 * g11 - g01 * r1) / det
            m1 = (g00 * r1 - r0 * g01) / det
        elif k == 3:
            c00 = g11 * g22 - g12 * g12
            c01 = g12 * g02 - g01 * g22
            c02 = g01 * g12 - g11 * g02
            det = g00 * c00 + g01 * c01 + g02 * c02
            if det <= 1e-12 * g00 * g11 * g22:
                continue
            c11 = g00 * g22 - g02 * g02
            c12 = g01 * g02 - g00 * g12
            c22 = g00 * g11 - g01 * g01
            m0 = (c00 * r0 + c01 * r1 + c02 * r2) / det
            m1 = (c01 * r0 + c11 * r1 + c12 * r2) / det
            m2 = (c02 * r0 + c12 * r1 + c22 * r2) / det
        l0 = 1.0 - m0 - m1 - m2
        if l0 < 0.0 or m0 < 0.0 or m1 < 0.0 or m2 < 0.0:
            continue
        if k == 3:
            return -1.0  # the origin is inside the tetrahedron
        v0, v1, v2 = l0 * p0[0], l0 * p0[1], l0 * p0[2]
        if k >= 1:
            v0 += m0 * W[idx[0], 0]
            v1 += m0 * W[idx[0], 1]
            v2 += m0 * W[idx[0], 2]
        if k >= 2:
            v0 += m1 * W[idx[1], 0]
            v1 += m1 * W[idx[1], 1]
            v2 += m1 * W[idx[1], 2]
        nv = v0 * v0 + v1 * v1 + v2 * v2
        if nv < best:
            best = nv
            lam[:] = 0.0
            lam[last] = l0
            if k >= 1:
                lam[idx[0]] = m0
            if k >= 2:
                lam[idx[1]] = m1
    return best


@njit(cache=True, inline="always")
def _support_pair(ta, pa, Ra, ca, tb, pb, Rb, cb, v0, v1, v2):
    """GJK's new vertex along v: A's support point against v, B's along v, and v·v and v·w
    for w = a − b."""
    _, a0, a1, a2 = _support(ta, pa, Ra, ca, -v0, -v1, -v2)
    _, b0, b1, b2 = _support(tb, pb, Rb, cb, v0, v1, v2)
    w0, w1, w2 = a0 - b0, a1 - b1, a2 - b2
    return a0, a1, a2, b0, b1, b2, v0 * v0 + v1 * v1 + v2 * v2, v0 * w0 + v1 * w1 + v2 * w2


@njit(cache=True)
def pair_distance(ta, pa, Ra, ca, tb, pb, Rb, cb, out, cutoff=np.inf, overlap_only=False):
    """Signed distance between convex shapes A and B; `out` gets the witness point on A, the
    one on B and the unit normal from B to A (9 values). If the shapes are proven farther apart
    than `cutoff`, returns a lower bound ≥ cutoff at once and leaves `out` unset. Separation by
    GJK on the shapes' support functions; overlap (or contact closer than `_TOUCH`) by
    `_penetration`. `overlap_only` (for yes/no checks against a cutoff ≥ 0): once GJK's
    simplex holds the origin, returns −1 at once, unset `out`, instead of the depth, which is
    then negative anyway (every support overlap of shapes whose Minkowski difference holds the
    origin inside is positive)."""
    v0, v1, v2 = ca[0] - cb[0], ca[1] - cb[1], ca[2] - cb[2]
    if v0 * v0 + v1 * v1 + v2 * v2 < 1e-24:
        v0 = 1.0
    # the first support pair before the scratch is allocated: along the centres' line most
    # pairs that pass the AABB test are already proven apart
    a0, a1, a2, b0, b1, b2, vv, vw = _support_pair(ta, pa, Ra, ca, tb, pb, Rb, cb, v0, v1, v2)
    if vw > 0.0 and vw * vw > cutoff * cutoff * vv:
        return vw / np.sqrt(vv)  # a separating plane farther than the cutoff
    W = np.empty((4, 3))
    WA = np.empty((4, 3))
    WB = np.empty((4, 3))
    lam = np.zeros(4)
    idx = np.empty(3, dtype=np.int64)
    n = 0
    dist2 = np.inf
    for it in range(_MAX_ITER):
        if it > 0:
            a0, a1, a2, b0, b1, b2, vv, vw = _support_pair(
                ta, pa, Ra, ca, tb, pb, Rb, cb, v0, v1, v2
            )
            if vw > 0.0 and vw * vw > cutoff * cutoff * vv:
                return vw / np.sqrt(vv)  # a separating plane farther than the cutoff
            if n > 0 and vv - vw <= _GJK_REL * vv:
                break
        W[n, 0], W[n, 1], W[n, 2] = a0 - b0, a1 - b1, a2 - b2
        WA[n, 0], WA[n, 1], WA[n, 2] = a0, a1, a2
        WB[n, 0], WB[n, 1], WB[n, 2] = b0, b1, b2
        n += 1
        d2 = _closest_on_simplex(W, n, lam, idx)
        if overlap_only and d2 < 0.0:
            return -1.0
        if d2 < 0.0 or d2 < _TOUCH * _TOUCH:
            dist2 = 0.0
            break
        if d2 >= dist2:  # no progress: converged to round-off
            break
        dist2 = d2
        m = 0
        v0 = v1 = v2 = 0.0
        for i in range(n):
            if lam[i] > 0.0:
                v0 += lam[i] * W[i, 0]
                v1 += lam[i] * W[i, 1]
                v2 += lam[i] * W[i, 2]
                for c in range(3):
                    W[m, c], WA[m, c], WB[m, c] = W[i, c], WA[i, c], WB[i, c]
                lam[m] = lam[i]
                m += 1
        n = m
    if dist2 > 0.0:
        x0 = x1 = x2 = y0 = y1 = y2 = 0.0
        for i in range(n):
            x0 += lam[i] * WA[i, 0]
            x1 += lam[i] * WA[i, 1]
            x2 += lam[i] * WA[i, 2]
            y0 += lam[i] * WB[i, 0]
            y1 += lam[i] * WB[i, 1]
            y2 += lam[i] * WB[i, 2]
        e0, e1, e2 = x0 - y0, x1 - y1, x2 - y2
        dist = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        if dist > _TOUCH:
            out[0], out[1], out[2] = x0, x1, x2
            out[3], out[4], out[5] = y0, y1, y2
            out[6], out[7], out[8] = e0 / dist, e1 / dist, e2 / dist
            return dist
    return min(_penetration(ta, pa, Ra, ca, tb, pb, Rb, cb, out), 0.0)


@njit(cache=True, inline="always")
def _half_extent(typ, par, R, i):
    """Half extent of the shape's world AABB along world axis i."""
    if typ == SPHERE:
        return par[0]
    if typ == CYLINDER:
        a = abs(R[i, 2])
        return par[1] * a + par[0] * np.sqrt(max(0.0, 1.0 - a * a))
    return par[0] * abs(R[i, 0]) + par[1] * abs(R[i, 1]) + par[2] * abs(R[i, 2])


@njit(cache=True, inline="always")
def _far(ts, hs, ot, oh, margin):
    """Are two world AABBs (centres, half extents) more than `margin` apart along some axis?"""
    for i in range(3):
        if abs(ts[i] - ot[i]) - hs[i] - oh[i] >= margin:
            return True
    return False


# --- kinematics and batched queries -------------------------------------------------------------
#
# The model reaches the kernels as one `GeometryKernel` G (`GeometryModel.kernel_args`), and
# each batch allocates one workspace W = (Rj, pj, zj, Rs, ts, hs, witness) (`workspace`).


class GeometryKernel(NamedTuple):
    """The geometry model as arrays, the one argument of the compiled checks (`edge_free`,
    the RRT-Connect kernel): the chain (`KinematicChain` placements and axes, the world pose of
    the base), the robot's S shapes (parent joint, 0 = the base; pose in that joint's frame;
    type SPHERE/CYLINDER/BOX; parameters; bounding radius), the O obstacles (type, parameters,
    world rotation and centre, world AABB half extents, static or not) and the checked self
    pairs (P, 2) of shape indices. The kernels unpack it by position, as numba tuples."""

    placements: np.ndarray
    axes: np.ndarray
    T_base: np.ndarray
    s_joint: np.ndarray
    s_T: np.ndarray
    s_type: np.ndarray
    s_par: np.ndarray
    s_bound: np.ndarray
    o_type: np.ndarray
    o_par: np.ndarray
    o_R: np.ndarray
    o_t: np.ndarray
    o_h: np.ndarray
    o_static: np.ndarray
    pairs: np.ndarray


@njit(cache=True)
def _frames(placements, axes, T_base, q, Rj, pj, zj, tmp, K):
    """World rotation/origin of every joint frame after its rotation (index 0 = the base) and
    every joint's world axis; tmp and K: 3x3 scratch. Indexed element by element (a view of
    an array costs a reference count in numba, more than the arithmetic at this size), with
    the products in `mm3`'s order."""
    for a in range(3):
        pj[0, a] = T_base[a, 3]
        for b in range(3):
            Rj[0, a, b] = T_base[a, b]
    for j in range(len(q)):
        for a in range(3):
            pj[j + 1, a] = (
                pj[j, a] + Rj[j, a, 0] * placements[j, 0, 3] + Rj[j, a, 1] * placements[j, 1, 3]
                + Rj[j, a, 2] * placements[j, 2, 3]
            )  # fmt: skip
            for b in range(3):
                tmp[a, b] = (
                    Rj[j, a, 0] * placements[j, 0, b] + Rj[j, a, 1] * placements[j, 1, b]
                    + Rj[j, a, 2] * placements[j, 2, b]
                )  # fmt: skip
        for a in range(3):
            zj[j, a] = tmp[a, 0] * axes[j, 0] + tmp[a, 1] * axes[j, 1] + tmp[a, 2] * axes[j, 2]
        rodrigues(axes[j], q[j], K)
        for a in range(3):
            for b in range(3):
                Rj[j + 1, a, b] = tmp[a, 0] * K[0, b] + tmp[a, 1] * K[1, b] + tmp[a, 2] * K[2, b]


@njit(cache=True)
def _shape_poses(Rj, pj, s_joint, s_T, s_type, s_par, Rs, ts, hs):
    """World pose (Rs, ts) and AABB half extents hs of every robot shape (indexed as in
    `_frames`)."""
    for s in range(len(s_joint)):
        j = s_joint[s]
        for a in range(3):
            ts[s, a] = (
                pj[j, a] + Rj[j, a, 0] * s_T[s, 0, 3] + Rj[j, a, 1] * s_T[s, 1, 3]
                + Rj[j, a, 2] * s_T[s, 2, 3]
            )  # fmt: skip
            for b in range(3):
                Rs[s, a, b] = (
                    Rj[j, a, 0] * s_T[s, 0, b] + Rj[j, a, 1] * s_T[s, 1, b]
                    + Rj[j, a, 2] * s_T[s, 2, b]
                )  # fmt: skip
        R, par = Rs[s], s_par[s]
        for a in range(3):
            hs[s, a] = _half_extent(s_type[s], par, R, a)


@njit(cache=True)
def workspace(dof, S):
    """Scratch of one thread's checks: joint frames (Rj, pj, zj), shape poses and AABBs (Rs, ts,
    hs), a witness (9), two 3x3 for `_frames`, the robot's world AABB (lo, hi) and the
    (shape, obstacle) pair that last failed `_free_one` (−1: none yet)."""
    return (
        np.empty((dof + 1, 3, 3)), np.empty((dof + 1, 3)), np.empty((dof, 3)),
        np.empty((S, 3, 3)), np.empty((S, 3)), np.empty((S, 3)), np.empty(9),
        np.empty((3, 3)), np.empty((3, 3)), np.empty(6), np.full(2, -1, dtype=np.int64),
    )  # fmt: skip


@njit(cache=True, inline="always")
def _pose_shapes(q, G, W):
    """Fill the workspace with the joint frames and robot shape poses at q."""
    Rj, pj, zj, Rs, ts, hs = W[0], W[1], W[2], W[3], W[4], W[5]
    _frames(G[0], G[1], G[2], q, Rj, pj, zj, W[7], W[8])
    _shape_poses(Rj, pj, G[3], G[4], G[5], G[6], Rs, ts, hs)


@njit(cache=True)
def _obstacle_distance(s, o, Rs, ts, s_type, s_par, s_bound, o_type, o_par, o_R, o_t, w,
                       cutoff, overlap_only=False):  # fmt: skip
    """Signed distance of robot shape s to obstacle o (witness in w), or a value ≥ cutoff once
    they are proven farther apart: the shape's bounding ball, then GJK. Callers test the world
    AABBs first (`_far`), in their loop: most pairs end there, before any call."""
    x = ts[s]
    y0, y1, y2 = _project(o_type[o], o_par[o], o_R[o], o_t[o], x[0], x[1], x[2])
    if np.sqrt((x[0] - y0) ** 2 + (x[1] - y1) ** 2 + (x[2] - y2) ** 2) - s_bound[s] >= cutoff:
        return cutoff
    return pair_distance(
        s_type[s],
        s_par[s],
        Rs[s],
        ts[s],
        o_type[o],
        o_par[o],
        o_R[o],
        o_t[o],
        w,
        cutoff,
        overlap_only,
    )


@njit(cache=True)
def _self_distance(sa, sb, Rs, ts, s_type, s_par, s_bound, w, cutoff, overlap_only=False):
    """As `_obstacle_distance`, for the robot shapes sa and sb."""
    if np.sqrt(np.sum((ts[sa] - ts[sb]) ** 2)) - s_bound[sa] - s_bound[sb] >= cutoff:
        return cutoff
    return pair_distance(
        s_type[sa],
        s_par[sa],
        Rs[sa],
        ts[sa],
        s_type[sb],
        s_par[sb],
        Rs[sb],
        ts[sb],
        w,
        cutoff,
        overlap_only,
    )


@njit(cache=True, inline="always")
def _add_gradient(g, sign, joint, pj, zj, x0, x1, x2, n0, n1, n2):
    """g += sign · n · (z_k × (x − o_k)) for the joints k moving point x."""
    for k in range(joint):
        r0, r1, r2 = x0 - pj[k + 1, 0], x1 - pj[k + 1, 1], x2 - pj[k + 1, 2]
        z0, z1, z2 = zj[k, 0], zj[k, 1], zj[k, 2]
        g[k] += sign * (
            n0 * (z1 * r2 - z2 * r1) + n1 * (z2 * r0 - z0 * r2) + n2 * (z0 * r1 - z1 * r0)
        )


@njit(cache=True)
def _distance_rows(Q, G, margin, out_d, out_g, out_n):
    """Rows of every configuration into its own block of out_d / out_g; out_n = rows used."""
    (_, _, _, s_joint, _, s_type, s_par, s_bound,
     o_type, o_par, o_R, o_t, o_h, _, pairs) = G  # fmt: skip
    B, dof = Q.shape
    S, O = len(s_joint), len(o_type)
    block = out_d.shape[0] // B
    W = workspace(dof, S)
    pj, zj, Rs, ts, hs, w = W[1], W[2], W[3], W[4], W[5], W[6]
    for b in range(B):
        _pose_shapes(Q[b], G, W)
        row = b * block
        for s in range(S):
            if s_joint[s] == 0:
                continue  # fixed to the base: no gradient, nothing to optimise
            for o in range(O):
                if _far(ts[s], hs[s], o_t[o], o_h[o], margin):
                    continue
                d = _obstacle_distance(
                    s, o, Rs, ts, s_type, s_par, s_bound, o_type, o_par, o_R, o_t, w, margin
                )
                if d >= margin:
                    continue
                out_d[row] = d
                g = out_g[row]
                g[:] = 0.0
                _add_gradient(g, 1.0, s_joint[s], pj, zj, w[0], w[1], w[2], w[6], w[7], w[8])
                row += 1
        for i in range(len(pairs)):
            sa, sb = pairs[i, 0], pairs[i, 1]
            if _far(ts[sa], hs[sa], ts[sb], hs[sb], margin):
                continue
            d = _self_distance(sa, sb, Rs, ts, s_type, s_par, s_bound, w, margin)
            if d >= margin:
                continue
            out_d[row] = d
            g = out_g[row]
            g[:] = 0.0
            _add_gradient(g, 1.0, s_joint[sa], pj, zj, w[0], w[1], w[2], w[6], w[7], w[8])
            _add_gradient(g, -1.0, s_joint[sb], pj, zj, w[3], w[4], w[5], w[6], w[7], w[8])
            row += 1
        out_n[b] = row - b * block


@njit(cache=True, inline="always")
def _far_rows(A, i, HA, B, j, HB, margin):
    """`_far` of the AABBs A[i], HA[i] and B[j], HB[j], indexed in place (no array views)."""
    for a in range(3):
        if abs(A[i, a] - B[j, a]) - HA[i, a] - HB[j, a] >= margin:
            return True
    return False


@njit(cache=True, inline="always")
def _near_box(o_t, o_h, o, box, margin):
    """Is obstacle o's world AABB within `margin` of the box (lo, hi) on every axis?"""
    for a in range(3):
        if o_t[o, a] - o_h[o, a] - box[3 + a] >= margin or box[a] - o_t[o, a] - o_h[o, a] >= margin:
            return False
    return True


@njit(cache=True)
def _free_one(q, G, clearance, W):
    """Is configuration q collision-free (no robot shape within `clearance` of an obstacle or of
    a checked robot shape)? W: a workspace from `workspace`.

    The answer is that of checking every robot-shape / obstacle pair whose AABBs are within
    `clearance` and every checked self pair; three shortcuts only reach it sooner. The pair
    that failed the last call on W is tried first (consecutive checks along an edge tend to
    fail on the same pair); an obstacle whose AABB is farther than `clearance` from the whole
    robot's skips its loop over shapes; and a pair whose GJK simplex holds the origin is
    counted as a collision without computing its depth (`pair_distance`'s overlap_only)."""
    (_, _, _, s_joint, _, s_type, s_par, s_bound,
     o_type, o_par, o_R, o_t, o_h, o_static, pairs) = G  # fmt: skip
    Rs, ts, hs, w, box, last = W[3], W[4], W[5], W[6], W[9], W[10]
    only = clearance >= 0.0
    _pose_shapes(q, G, W)
    S, O = len(s_joint), len(o_type)
    s, o = last[0], last[1]
    if 0 <= s < S and 0 <= o < O and not (s_joint[s] == 0 and o_static[o]):
        if not _far_rows(ts, s, hs, o_t, o, o_h, clearance):
            d = _obstacle_distance(
                s, o, Rs, ts, s_type, s_par, s_bound, o_type, o_par, o_R, o_t, w, clearance, only
            )
            if d < clearance:
                return False
    for a in range(3):
        box[a], box[3 + a] = np.inf, -np.inf
    for s in range(S):
        for a in range(3):
            box[a] = min(box[a], ts[s, a] - hs[s, a])
            box[3 + a] = max(box[3 + a], ts[s, a] + hs[s, a])
    for o in range(O):
        if not _near_box(o_t, o_h, o, box, clearance):
            continue  # apart from every robot shape's AABB
        for s in range(S):
            if (s_joint[s] == 0 and o_static[o]) or _far_rows(ts, s, hs, o_t, o, o_h, clearance):
                continue  # the base rests on the static scene; or the AABBs are apart
            d = _obstacle_distance(
                s, o, Rs, ts, s_type, s_par, s_bound, o_type, o_par, o_R, o_t, w, clearance, only
            )
            if d < clearance:
                last[0], last[1] = s, o
                return False
    for i in range(len(pairs)):
        sa, sb = pairs[i, 0], pairs[i, 1]
        if _far_rows(ts, sa, hs, ts, sb, hs, clearance):
            continue
        if _self_distance(sa, sb, Rs, ts, s_type, s_par, s_bound, w, clearance, only) < clearance:
            return False
    return True


@njit(cache=True, nogil=True)
def _collision_free(Q, G, clearance, out):
    """out[b] = `_free_one(Q[b])`."""
    W = workspace(Q.shape[1], len(G[3]))
    for b in range(len(Q)):
        out[b] = _free_one(Q[b], G, clearance, W)


@njit(cache=True)
def _steps_free(a, b, n, last, G, W):
    """Are the points a + k/n·(b − a), k = 1..last, collision-free? Coarse to fine (every 8th
    point, then the points between), so that a blocked segment is usually rejected after a few
    checks."""
    q = np.empty(len(a))
    stride = 1
    while stride * 2 <= min(last, 8):
        stride *= 2
    first = True
    while stride >= 1:
        for k in range(stride, last + 1, stride):
            if not first and (k // stride) % 2 == 0:
                continue  # checked at the coarser stride
            t = k / n
            for j in range(len(a)):
                q[j] = a[j] + t * (b[j] - a[j])
            if not _free_one(q, G, 0.0, W):
                return False
        if stride == 1:
            break
        stride //= 2
        first = False
    return True


@njit(cache=True, inline="always")
def _segment_steps(a, b, resolution):
    """Steps n of the segment a→b such that no joint moves more than `resolution` per step."""
    gap = 0.0
    for j in range(len(a)):
        gap = max(gap, abs(b[j] - a[j]))
    return max(1, int(np.ceil(gap / resolution - 1e-12)))


@njit(cache=True)
def edge_free(a, b, G, resolution, W):
    """Are all points of the segment a→b (no joint gap above `resolution`) collision-free?
    The end b included, a assumed checked; coarse to fine (`_steps_free`)."""
    n = _segment_steps(a, b, resolution)
    return _steps_free(a, b, n, n, G, W)


@njit(cache=True, nogil=True)
def _segments_free(QA, QB, G, resolution, out):
    """out[i] = are the interior points of the segment QA[i]→QB[i] collision-free (the ends
    are not checked)? Releases the GIL: `GeometryModel.segments_free` runs chunks in threads."""
    W = workspace(QA.shape[1], len(G[3]))
    for i in range(len(QA)):
        n = _segment_steps(QA[i], QB[i], resolution)
        out[i] = _steps_free(QA[i], QB[i], n, n - 1, G, W)


@njit(cache=True)
def _path_free(path, G, resolution):
    W = workspace(path.shape[1], len(G[3]))
    if not _free_one(path[0], G, 0.0, W):
        return False
    for i in range(len(path) - 1):
        if not edge_free(path[i], path[i + 1], G, resolution, W):
            return False
    return True


# --- model ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Primitive:
    """A convex primitive: kind 'sphere' (radius), 'cylinder' (radius, half length along its z)
    or 'box' (half extents), posed by a 4x4 transform."""

    kind: str
    params: tuple[float, float, float]
    pose: np.ndarray

    @property
    def bound(self) -> float:
        """Radius of a ball about the centre that contains the shape."""
        a, b, c = self.params
        if self.kind == "sphere":
            return a
        if self.kind == "cylinder":
            return float(np.hypot(a, b))
        return float(np.sqrt(a * a + b * b + c * c))


def _origin(el: ET.Element | None) -> np.ndarray:
    T = np.eye(4)
    if el is None:
        return T
    xyz = [float(v) for v in el.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in el.get("rpy", "0 0 0").split()]
    T[:3, :3] = pin.rpy.rpyToMatrix(*rpy)
    T[:3, 3] = xyz
    return T


def urdf_collision_shapes(urdf: Path) -> dict[str, list[Primitive]]:
    """The collision primitives of every link, posed in the link frame. Meshes are refused:
    this model (and the project's URDFs) use spheres, cylinders and boxes only."""
    root = ET.parse(urdf).getroot()
    out: dict[str, list[Primitive]] = {}
    for link in root.iter("link"):
        name = link.get("name", "")
        for col in link.findall("collision"):
            geo = col.find("geometry")
            shape = None if geo is None or len(geo) == 0 else geo[0]
            if shape is None or shape.tag not in _KINDS:
                tag = "nothing" if shape is None else shape.tag
                raise ValueError(
                    f"{urdf}: link {name!r}: collision geometry {tag!r} is not supported "
                    "(use sphere, cylinder or box)"
                )
            T = _origin(col.find("origin"))
            if shape.tag == "sphere":
                params = (float(shape.get("radius")), 0.0, 0.0)
            elif shape.tag == "cylinder":
                params = (float(shape.get("radius")), float(shape.get("length")) / 2, 0.0)
            else:
                size = [float(v) / 2 for v in shape.get("size").split()]
                params = (size[0], size[1], size[2])
            out.setdefault(name, []).append(Primitive(shape.tag, params, T))
    return out


def _pack(prims: list[Primitive]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    n = len(prims)
    typ = np.array([_KINDS[p.kind] for p in prims], dtype=np.int64)
    par = np.array([p.params for p in prims], dtype=float).reshape(n, 3)
    R = np.array([p.pose[:3, :3] for p in prims], dtype=float).reshape(n, 3, 3)
    t = np.array([p.pose[:3, 3] for p in prims], dtype=float).reshape(n, 3)
    return typ, par, R, t


@njit(cache=True)
def _half_extents(typ, par, R):
    out = np.empty((len(typ), 3))
    for s in range(len(typ)):
        for i in range(3):
            out[s, i] = _half_extent(typ[s], par[s], R[s], i)
    return out


class GeometryModel:
    """The robot's collision shapes on its kinematic chain, and the scene's obstacles.

    Built from the robot (its pinocchio model and URDF) and a list of self-collision link pairs
    to check; obstacles are set with `set_obstacles` (static ones: shelf, floor, pedestal, which
    the base link may touch) and `set_objects`-style replacement of the movable ones.
    """

    def __init__(self, robot, self_pairs: list[tuple[str, str]]) -> None:
        self.robot = robot
        self.dof = robot.dof
        self.lower, self.upper = robot.lower, robot.upper
        model = robot.model
        chain = robot.chain
        self._placements = np.ascontiguousarray(chain.placements)
        self._axes = np.ascontiguousarray(chain.axes)
        link_shapes = urdf_collision_shapes(robot.urdf)
        joint, local, prims, self.shape_link = [], [], [], []
        for name, shapes in link_shapes.items():
            if not model.existFrame(name):
                raise ValueError(f"{robot.urdf}: link {name!r} is not in the kinematic model")
            frame = model.frames[model.getFrameId(name)]
            for sh in shapes:
                joint.append(int(frame.parentJoint))
                local.append(frame.placement.homogeneous @ sh.pose)
                prims.append(sh)
                self.shape_link.append(name)
        self._s_joint = np.array(joint, dtype=np.int64)
        self._s_T = np.array(local, dtype=float)
        self._s_type, self._s_par, _, _ = _pack(prims)
        self._s_bound = np.array([p.bound for p in prims], dtype=float)
        by_link: dict[str, list[int]] = {}
        for i, name in enumerate(self.shape_link):
            by_link.setdefault(name, []).append(i)
        pairs = [
            (a, b)
            for la, lb in self_pairs
            for a in by_link.get(la, [])
            for b in by_link.get(lb, [])
        ]
        self._pairs = np.array(pairs, dtype=np.int64).reshape(-1, 2)
        self._static: list[Primitive] = []
        self._objects: list[Primitive] = []
        self._pack_obstacles()

    @property
    def n_shapes(self) -> int:
        return len(self._s_joint)

    @property
    def obstacles(self) -> list[Primitive]:
        return self._static + self._objects

    def set_static(self, prims: list[Primitive]) -> None:
        """The static scene (shelf, floor, pedestal): the base link is allowed to rest on it."""
        self._static = list(prims)
        self._pack_obstacles()

    def set_objects(self, prims: list[Primitive]) -> None:
        """The unknown objects (checked against every robot shape)."""
        self._objects = list(prims)
        self._pack_obstacles()

    def _pack_obstacles(self) -> None:
        obs = self.obstacles
        self._o_type, self._o_par, self._o_R, self._o_t = _pack(obs)
        self._o_h = _half_extents(self._o_type, self._o_par, self._o_R)
        self._o_static = np.array(
            [True] * len(self._static) + [False] * len(self._objects), dtype=np.bool_
        )

    def kernel_args(self) -> GeometryKernel:
        """The model now (the robot's current base pose, the current obstacles) as the arrays
        the compiled checks take: for planners compiled against `edge_free` (RRT-Connect)."""
        return GeometryKernel(
            self._placements, self._axes, np.ascontiguousarray(self.robot.T_world_base),
            self._s_joint, self._s_T, self._s_type, self._s_par, self._s_bound,
            self._o_type, self._o_par, self._o_R, self._o_t, self._o_h, self._o_static,
            self._pairs,
        )  # fmt: skip

    def distance_terms(
        self, Q: np.ndarray, margin: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rows for shape pairs closer than `margin`: configuration index (M,), signed distance
        (M,) (negative = penetration), d distance / d q (M, dof). Shapes fixed to the base are
        left out (their distances do not depend on q)."""
        Q = np.ascontiguousarray(np.atleast_2d(np.asarray(Q, dtype=float)))
        B = len(Q)
        block = self.n_shapes * len(self._o_type) + len(self._pairs)
        out_d = np.empty(B * block)
        out_g = np.empty((B * block, self.dof))
        out_n = np.zeros(B, dtype=np.int64)
        _distance_rows(Q, self.kernel_args(), float(margin), out_d, out_g, out_n)
        keep = (np.arange(block)[None, :] < out_n[:, None]).ravel()
        idx = np.repeat(np.arange(B), out_n)
        return idx, out_d[keep], out_g[keep]

    def collision_free(
        self, Q: np.ndarray, clearance: float = 0.0, parallel: bool = False
    ) -> np.ndarray:
        """(B,) bool: no robot shape within `clearance` of an obstacle or a checked shape.
        `parallel`: split a large batch over `numba.get_num_threads()` threads."""
        Q = np.ascontiguousarray(np.atleast_2d(np.asarray(Q, dtype=float)))
        out = np.zeros(len(Q), dtype=np.bool_)
        G, c = self.kernel_args(), float(clearance)

        def run(sl: slice) -> None:
            _collision_free(Q[sl], G, c, out[sl])

        in_threads(len(Q), run, parallel)
        return out

    def are_valid(self, Q: np.ndarray, parallel: bool = False) -> np.ndarray:
        """(B,) bool: within the joint limits and collision-free (`parallel`: as in
        `collision_free`)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        ok = self.robot.within_limits(Q)
        if ok.any():
            ok[ok] = self.collision_free(Q[ok], parallel=parallel)
        return ok

    def segments_free(
        self, QA: np.ndarray, QB: np.ndarray, resolution: float, parallel: bool = False
    ) -> np.ndarray:
        """(B,) bool: is every interior point of the straight segment QA[i]→QB[i] collision-free,
        checked at ceil(L∞ length / `resolution`) equal steps (no joint moves more than
        `resolution` between checked points), coarse to fine? The ends are *not* checked:
        callers pass valid configurations (the decomposition: IK solutions the world accepted).
        A segment with an end outside the joint limits is reported blocked; otherwise its
        interior lies within them (the limit box is convex). `parallel`: as in
        `collision_free`."""
        QA = np.ascontiguousarray(np.atleast_2d(QA), dtype=float)
        QB = np.ascontiguousarray(np.atleast_2d(QB), dtype=float)
        if QA.shape != QB.shape:
            raise ValueError(f"segment ends differ in shape: {QA.shape} vs {QB.shape}")
        ok = self.robot.within_limits(QA) & self.robot.within_limits(QB)
        idx = np.flatnonzero(ok)
        if idx.size == 0:
            return ok
        A, B = QA[idx], QB[idx]
        free = np.zeros(len(idx), dtype=np.bool_)
        G, res = self.kernel_args(), float(resolution)

        def run(sl: slice) -> None:
            _segments_free(A[sl], B[sl], G, res, free[sl])

        in_threads(len(idx), run, parallel)
        ok[idx] = free
        return ok

    def path_free(self, path: np.ndarray, resolution: float) -> bool:
        """Is the polyline within the limits and collision-free, checked at configurations no
        more than `resolution` apart in every joint (one compiled call, coarse to fine)?"""
        path = np.ascontiguousarray(np.atleast_2d(path), dtype=float)
        if not np.all(self.robot.within_limits(path)):
            return False
        return bool(_path_free(path, self.kernel_args(), float(resolution)))
