"""TOPP-RA, compiled: time-optimal retiming of a joint-space path at velocity and acceleration
limits (Pham & Pham, "A new approach to time-optimal path parameterization based on reachability
analysis", 2018), the same law as `timing.retime_toppra` (toppra), at a fraction of its cost.

Both modes of the motion pipeline time every path with `retime_topp`, so the fast mode's
execution times are the full mode's law on the fast mode's path. The steps are toppra's, as
`retime_toppra` calls it:

1. the geometric path is the not-a-knot cubic spline through the waypoints over C-space arc
   length (toppra's `SplineInterpolator`), discretised on `gridpoints` + 1 equally spaced points;
2. at each grid point, |q'(s) ṡ| ≤ v_max and |q'(s) s̈ + q''(s) ṡ²| ≤ a_max, the acceleration
   constraint also imposed at the next point through x_{i+1} = x_i + 2 Δ_i u_i (toppra's
   "interpolation" discretisation), with x = ṡ², u = s̈; a backward pass computes each point's
   controllable set of x, a forward pass takes the greatest admissible u (both are 2-D LPs with
   one row per joint and bound, solved exactly by intersecting intervals);
3. the grid times t_i = Σ Δ_i / mean(ṡ) and the clamped cubic spline q(t) through the grid
   samples (toppra's `ParametrizeSpline`), sampled at `rate`; that spline can exceed the limits
   between grid points, so time is stretched uniformly until the sampled analytic velocities and
   accelerations are within them, and rounded up to whole samples.

`tests/test_motion.py` checks the sample counts and configurations against `retime_toppra`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hap_gym.motion.timing import dedupe_path

_INF = 1e18
_TINY = 1e-8  # toppra's TINY: a grid step slower than this average speed takes 5 s; faster, skip


@njit(cache=True)
def _x_interval(al, bl, gl, m):
    """(lo, hi) of x over {(u, x): al[k] u + bl[k] x ≤ gl[k] for k < m, x ≥ 0}; lo > hi if
    empty. For a given x every row bounds u from above (al > 0) or below (al < 0) or bounds x
    (al = 0); x is feasible iff every lower bound on u is at most every upper bound, a linear
    inequality in x for each pair of rows."""
    lo, hi = 0.0, _INF
    for k in range(m):
        if al[k] == 0.0:
            if bl[k] > 0.0:
                hi = min(hi, gl[k] / bl[k])
            elif bl[k] < 0.0:
                lo = max(lo, gl[k] / bl[k])
            elif gl[k] < 0.0:
                return 1.0, 0.0
    for p in range(m):
        if al[p] >= 0.0:
            continue
        for q in range(m):
            if al[q] <= 0.0:
                continue
            # (g_p - b_p x) / a_p ≤ (g_q - b_q x) / a_q, times a_p a_q < 0
            c = bl[q] * al[p] - bl[p] * al[q]
            r = gl[q] * al[p] - gl[p] * al[q]
            if c > 0.0:
                lo = max(lo, r / c)
            elif c < 0.0:
                hi = min(hi, r / c)
            elif r > 0.0:
                return 1.0, 0.0
    return lo, hi


@njit(cache=True)
def _u_max(al, bl, gl, m, x):
    """The greatest u with al[k] u + bl[k] x ≤ gl[k] for every k (the least bound if the upper
    bounds fall below the lower ones: round-off at the edge of a controllable set)."""
    lo, hi = -_INF, _INF
    for k in range(m):
        r = gl[k] - bl[k] * x
        if al[k] > 0.0:
            hi = min(hi, r / al[k])
        elif al[k] < 0.0:
            lo = max(lo, r / al[k])
    return hi if hi >= lo else lo


@njit(cache=True)
def _stage_rows(i, dq, ddq, ds, amax, xmax, k_lo, k_hi, al, bl, gl):
    """The rows of stage i's LP over (u_i, x_i): accelerations at i and, interpolated, at i + 1;
    x_i ≤ its velocity bound; x_i + 2 Δ_i u_i in the next point's controllable set."""
    d = dq.shape[1]
    two = 2.0 * ds[i]
    k = 0
    for j in range(d):
        a2 = dq[i + 1, j] + two * ddq[i + 1, j]
        al[k], bl[k], gl[k] = dq[i, j], ddq[i, j], amax[j]
        al[k + 1], bl[k + 1], gl[k + 1] = -dq[i, j], -ddq[i, j], amax[j]
        al[k + 2], bl[k + 2], gl[k + 2] = a2, ddq[i + 1, j], amax[j]
        al[k + 3], bl[k + 3], gl[k + 3] = -a2, -ddq[i + 1, j], amax[j]
        k += 4
    al[k], bl[k], gl[k] = 0.0, 1.0, xmax[i]
    al[k + 1], bl[k + 1], gl[k + 1] = two, 1.0, k_hi
    al[k + 2], bl[k + 2], gl[k + 2] = -two, -1.0, -k_lo
    return k + 3


@njit(cache=True)
def topp_ra(dq, ddq, ds, vmax, amax):
    """x_i = ṡ² at the N + 1 grid points (at rest at both ends) from the path's derivatives
    dq, ddq (N + 1, dof) at the points and the steps ds (N,); ok False if no admissible
    parameterisation exists."""
    n1, d = dq.shape
    N = n1 - 1
    xmax = np.empty(n1)
    for i in range(n1):
        v = _INF
        for j in range(d):
            a = abs(dq[i, j])
            if a > 1e-12:
                v = min(v, (vmax[j] / a) ** 2)
        xmax[i] = v
    m = 4 * d + 3
    al, bl, gl = np.empty(m), np.empty(m), np.empty(m)
    K = np.zeros((n1, 2))
    for i in range(N - 1, -1, -1):
        m = _stage_rows(i, dq, ddq, ds, amax, xmax, K[i + 1, 0], K[i + 1, 1], al, bl, gl)
        lo, hi = _x_interval(al, bl, gl, m)
        if lo > hi + 1e-12:
            return np.zeros(n1), False
        K[i, 0], K[i, 1] = lo, max(lo, hi)
    x = np.zeros(n1)
    if K[0, 0] > 1e-12:
        return x, False
    for i in range(N):
        m = _stage_rows(i, dq, ddq, ds, amax, xmax, K[i + 1, 0], K[i + 1, 1], al, bl, gl)
        u = _u_max(al, bl, gl, m, x[i])
        x[i + 1] = min(max(x[i] + 2.0 * ds[i] * u, K[i + 1, 0]), K[i + 1, 1])
    return x, True


@njit(cache=True)
def _not_a_knot_slopes(x, y):
    """First derivatives at the knots of the not-a-knot cubic spline through (x, y) (scipy's
    `CubicSpline` default, toppra's path): a line for 2 points, a parabola for 3."""
    n, d = y.shape
    h = np.diff(x)
    slope = np.empty((n - 1, d))
    for i in range(n - 1):
        for j in range(d):
            slope[i, j] = (y[i + 1, j] - y[i, j]) / h[i]
    m = np.empty((n, d))
    if n == 2:
        for j in range(d):
            m[0, j] = m[1, j] = slope[0, j]
        return m
    if n == 3:  # one parabola through the three points
        for j in range(d):
            c2 = (slope[1, j] - slope[0, j]) / (x[2] - x[0])
            m[0, j] = slope[0, j] - c2 * h[0]
            m[1, j] = slope[0, j] + c2 * h[0]
            m[2, j] = slope[1, j] + c2 * h[1]
        return m
    A = np.zeros((n, n))
    B = np.zeros((n, d))
    dl = x[2] - x[0]
    A[0, 0], A[0, 1] = h[1], dl
    dr = x[n - 1] - x[n - 3]
    A[n - 1, n - 2], A[n - 1, n - 1] = dr, h[n - 3]
    for j in range(d):
        B[0, j] = ((h[0] + 2.0 * dl) * h[1] * slope[0, j] + h[0] ** 2 * slope[1, j]) / dl
        B[n - 1, j] = (
            h[n - 2] ** 2 * slope[n - 3, j] + (2.0 * dr + h[n - 2]) * h[n - 3] * slope[n - 2, j]
        ) / dr
    for i in range(1, n - 1):
        A[i, i - 1], A[i, i], A[i, i + 1] = h[i], 2.0 * (h[i - 1] + h[i]), h[i - 1]
        for j in range(d):
            B[i, j] = 3.0 * (h[i] * slope[i - 1, j] + h[i - 1] * slope[i, j])
    return np.linalg.solve(A, B)


@njit(cache=True)
def _hermite(x, y, m, s, Q, dQ, ddQ):
    """Value, first and second derivative at the increasing points s of the cubic Hermite
    spline with knot slopes m."""
    n, d = y.shape
    k = 0
    for r in range(len(s)):
        while k < n - 2 and s[r] > x[k + 1]:
            k += 1
        h = x[k + 1] - x[k]
        t = (s[r] - x[k]) / h
        h00, h10 = 2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t
        h01, h11 = -2 * t**3 + 3 * t**2, t**3 - t**2
        d00, d10 = (6 * t**2 - 6 * t) / h, 3 * t**2 - 4 * t + 1
        d01, d11 = (-6 * t**2 + 6 * t) / h, 3 * t**2 - 2 * t
        e00, e10 = (12 * t - 6) / h**2, (6 * t - 4) / h
        e01, e11 = (-12 * t + 6) / h**2, (6 * t - 2) / h
        for j in range(d):
            ya, yb, ma, mb = y[k, j], y[k + 1, j], m[k, j], m[k + 1, j]
            Q[r, j] = h00 * ya + h10 * h * ma + h01 * yb + h11 * h * mb
            dQ[r, j] = d00 * ya + d10 * ma + d01 * yb + d11 * mb
            ddQ[r, j] = e00 * ya + e10 * ma + e01 * yb + e11 * mb


@njit(cache=True)
def _clamped_moments(t, y):
    """Second derivatives (n, dof) at the knots of the cubic spline through (t, y) with zero
    slope at both ends (toppra's `ParametrizeSpline` at rest), by the Thomas algorithm."""
    n, d = y.shape
    M = np.zeros((n, d))
    if n < 2:
        return M
    h = np.diff(t)
    a, b, c = np.zeros(n), np.zeros(n), np.zeros(n)
    r = np.zeros((n, d))
    b[0], c[0] = 2.0 * h[0], h[0]
    a[n - 1], b[n - 1] = h[n - 2], 2.0 * h[n - 2]
    for j in range(d):
        r[0, j] = 6.0 * (y[1, j] - y[0, j]) / h[0]
        r[n - 1, j] = -6.0 * (y[n - 1, j] - y[n - 2, j]) / h[n - 2]
    for i in range(1, n - 1):
        a[i], b[i], c[i] = h[i - 1], 2.0 * (h[i - 1] + h[i]), h[i]
        for j in range(d):
            r[i, j] = 6.0 * ((y[i + 1, j] - y[i, j]) / h[i] - (y[i, j] - y[i - 1, j]) / h[i - 1])
    cp = np.zeros(n)
    cp[0] = c[0] / b[0]
    for j in range(d):
        r[0, j] /= b[0]
    for i in range(1, n):
        den = b[i] - a[i] * cp[i - 1]
        cp[i] = c[i] / den
        for j in range(d):
            r[i, j] = (r[i, j] - a[i] * r[i - 1, j]) / den
    for j in range(d):
        M[n - 1, j] = r[n - 1, j]
    for i in range(n - 2, -1, -1):
        for j in range(d):
            M[i, j] = r[i, j] - cp[i] * M[i + 1, j]
    return M


@njit(cache=True)
def _sample(t, y, M, tau, Q, V, A):
    """Value, first and second derivative of the spline (t, y, M) at the increasing times tau."""
    n, d = y.shape
    k = 0
    for s in range(len(tau)):
        x = tau[s]
        while k < n - 2 and x > t[k + 1]:
            k += 1
        h = t[k + 1] - t[k]
        wa = (t[k + 1] - x) / h
        wb = (x - t[k]) / h
        for j in range(d):
            Ma, Mb = M[k, j], M[k + 1, j]
            Q[s, j] = (
                wa * y[k, j]
                + wb * y[k + 1, j]
                + ((wa**3 - wa) * Ma + (wb**3 - wb) * Mb) * h * h / 6.0
            )
            V[s, j] = (y[k + 1, j] - y[k, j]) / h + (
                (3 * wb * wb - 1) * Mb - (3 * wa * wa - 1) * Ma
            ) * h / 6.0
            A[s, j] = wa * Ma + wb * Mb


@njit(cache=True)
def _limit_ratio(V, A, scale, vmax, amax):
    """max over samples and joints of |v| / v_max and sqrt(|a| / a_max) after stretching time by
    `scale`."""
    r = 0.0
    for s in range(V.shape[0]):
        for j in range(V.shape[1]):
            r = max(r, abs(V[s, j]) / scale / vmax[j], np.sqrt(abs(A[s, j]) / scale**2 / amax[j]))
    return r


@njit(cache=True)
def _retime(path, vmax, amax, rate, gridpoints):
    """`retime_topp`'s work on a deduplicated path of at least 2 points: (ok, times, Q)."""
    n, d = path.shape
    s = np.zeros(n)
    for i in range(1, n):
        s[i] = s[i - 1] + np.sqrt(np.sum((path[i] - path[i - 1]) ** 2))
    slopes = _not_a_knot_slopes(s, path)
    N = max(gridpoints, n)
    grid = np.linspace(0.0, s[-1], N + 1)
    q_grid, dq, ddq = np.empty((N + 1, d)), np.empty((N + 1, d)), np.empty((N + 1, d))
    _hermite(s, path, slopes, grid, q_grid, dq, ddq)
    ds = np.diff(grid)
    x, ok = topp_ra(dq, ddq, ds, vmax, amax)
    empty = (np.zeros(0), np.zeros((0, d)))
    if not ok:
        return False, empty[0], empty[1]
    # grid times from the mean speed of each step (toppra's ParametrizeSpline), tiny steps out
    keep = np.ones(N + 1, dtype=np.bool_)
    tg_all = np.zeros(N + 1)
    for i in range(N):
        mean = 0.5 * (np.sqrt(max(x[i], 0.0)) + np.sqrt(max(x[i + 1], 0.0)))
        step = ds[i] / mean if mean > _TINY else 5.0
        tg_all[i + 1] = tg_all[i] + step
        keep[i + 1] = step >= _TINY
    tg = tg_all[keep]
    qg = q_grid[keep]
    if len(tg) < 2 or not np.isfinite(tg[-1]) or tg[-1] <= 0.0:
        return False, empty[0], empty[1]
    M = _clamped_moments(tg, qg)
    dur, dt, scale = tg[-1], 1.0 / rate, 1.0
    Q = np.empty((1, d))
    m = 1
    for _ in range(10):
        m = max(1, int(np.ceil(dur * scale / dt)))
        scale = m * dt / dur
        tau = np.linspace(0.0, dur, m + 1)
        Q, V, A = np.empty((m + 1, d)), np.empty((m + 1, d)), np.empty((m + 1, d))
        _sample(tg, qg, M, tau, Q, V, A)
        ratio = _limit_ratio(V, A, scale, vmax, amax)
        if ratio <= 1.0 + 1e-9:
            break
        scale *= ratio * (1.0 + 1e-6)
    Q[0], Q[m] = path[0], path[n - 1]
    return True, np.arange(m + 1) * dt, Q


def retime_topp(
    path: np.ndarray,
    vmax: np.ndarray,
    amax: np.ndarray,
    rate: float = 250.0,
    gridpoints: int = 100,
) -> tuple[np.ndarray, np.ndarray] | None:
    """TOPP-RA retiming of the spline through `path` (module docstring): (times (N,), Q (N, dof))
    on a uniform grid at `rate`, at rest at both ends, or None if no admissible parameterisation
    exists. Like `timing.retime_toppra`, the samples lie on a spline that may bulge between the
    waypoints: callers validate them."""
    path = np.ascontiguousarray(dedupe_path(np.asarray(path, dtype=float)))
    if len(path) < 2:
        return np.zeros(1), np.atleast_2d(path).copy()
    ok, times, Q = _retime(path, _limits(vmax), _limits(amax), float(rate), int(gridpoints))
    return (times, Q) if ok else None


def _limits(x: np.ndarray) -> np.ndarray:
    """A read-only contiguous copy: the kernel is compiled for one array type, the planner's
    read-only limits (`resolve_limits`), whatever a caller passes (a writable array would
    compile a second `_retime`, 10 s)."""
    a = np.array(x, dtype=float, order="C")
    a.setflags(write=False)
    return a
