"""The paper's trajectory metrics (Sec. VI-A), as it defines them, on a planner's waypoint path.

The paper times the output of TrajOpt (a fixed number of waypoints) "assuming the arms are operating
at their maximum joint velocities", and takes the max trajectory jerk as "the maximum joint jerk
norm of an executed trajectory … computed numerically using the finite difference method".

**Time law.** At maximum joint velocities every waypoint-to-waypoint piece is traversed at
constant velocity, as fast as its limiting joint allows: the piece q_i → q_{i+1} takes
Δt_i = max_j |Δq_ij| / v_j, so at least one joint always moves at its limit and none exceeds it.
The execution time is Σ Δt_i. There is no acceleration limit in this law (that is what "at their
maximum joint velocities" says), so the trajectory starts and ends at speed; its jerk comes from
the changes of velocity at the waypoints, i.e. from the path's shape and from how its limiting
joint changes, not from a retimer's bang-bang switching (the TOPP-RA column, see `timing.py`).

**Finite differences.** The waypoints with their times t_i are the executed trajectory's samples.
The jerk at each run of four consecutive samples is 6 × the third divided difference
q[t_k, …, t_{k+3}], the exact third derivative of the cubic through the four timed samples (on a
uniform grid it is Δ³q / h³, `timing.max_jerk`'s formula). The figure is the max over k of the
L2 norm over joints.

**Which grid.** The law's samples are the waypoints themselves: there is no sample rate to choose.
Sampling the piecewise-linear law uniformly at a rate instead is no measure at all: a
velocity step Δv at a waypoint reads about Δv / h², without bound (measured on the test paths of
`tests/test_measure.py`, 2 joints at 1 rad/s, both 1.09 rad long: the kinked one reads 8.8e3 /
3.5e4 / 1.4e5 rad/s³ at 100 / 200 / 400 Hz, ∝ rate², and even the smooth one, as its 16-point
polyline, 1.2e3 / 5.0e3 / 2.0e4). On the waypoint grid the smooth path reads 5.87 / 6.12 / 6.18
rad/s³ at 16 / 32 / 64 points (its analytic jerk: 6.20) and the kinked one 201 / 852 / 3,507.
On the waypoint grid the figure
depends only on the path:
- for a path sampled from a smooth curve whose limiting joint does not change, it converges to
  the curve's analytic jerk under the law as the waypoints get denser (the test: within 5 % from
  32 to 64 waypoints, within 10 % of the analytic value at 16);
- a path with a corner reads |Δv| / Δt² at the corner, which grows with the waypoint density
  (∝ n² for a fixed corner): the law's jerk at a corner is an impulse.
So figures compare across methods only at one waypoint count: the optimiser's (`n_waypoints`
in the env's motion settings, 16 for every env here; the paper's TrajOpt used its own fixed count).
A path with fewer points (a valid straight line, a fallback path kept as is) is subdivided to
that count first, its vertices kept, each piece split evenly in proportion to its duration, so
that every trajectory is measured on the same grid; a path with more points is measured as is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from hap_gym.motion.timing import dedupe_path


@dataclass(frozen=True)
class PaperMeasure:
    """The paper's measures of one trajectory: execution time at the velocity limits (s) and max
    joint-jerk norm (rad/s³), on `points` waypoints."""

    exec_time_s: float
    max_jerk: float
    points: int


def _vmax(vmax: np.ndarray | float, dof: int) -> np.ndarray:
    v = np.broadcast_to(np.asarray(vmax, float), (dof,)).copy()
    if not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ValueError(f"vmax must be positive and finite per joint, got {v}")
    return v


def vmax_times(path: np.ndarray, vmax: np.ndarray | float) -> np.ndarray:
    """Times of the waypoints under the max-velocity law: t_0 = 0, Δt_i = max_j |Δq_ij| / v_j."""
    path = np.atleast_2d(np.asarray(path, float))
    v = _vmax(vmax, path.shape[1])
    if len(path) < 2:
        return np.zeros(len(path))
    dt = (np.abs(np.diff(path, axis=0)) / v).max(axis=1)
    return np.r_[0.0, np.cumsum(dt)]


def subdivide(path: np.ndarray, n: int, vmax: np.ndarray | float) -> np.ndarray:
    """`path` with points added up to `n` in all: vertices kept, each piece split into equal parts,
    the extra points given to pieces in proportion to their duration (largest remainder)."""
    path = np.atleast_2d(np.asarray(path, float))
    m = len(path) - 1
    if m < 1 or len(path) >= n:
        return path
    dt = np.diff(vmax_times(path, vmax))
    extra = n - len(path)
    share = extra * dt / dt.sum() if dt.sum() > 0 else np.full(m, extra / m)
    k = np.floor(share).astype(int)
    rest = extra - int(k.sum())
    if rest:
        k[np.argsort(-(share - k), kind="stable")[:rest]] += 1
    out = [path[:1]]
    for i in range(m):
        f = np.arange(1, k[i] + 2)[:, None] / (k[i] + 1)
        out.append(path[i] + f * (path[i + 1] - path[i]))
    return np.vstack(out)


def jerk_norms(times: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """‖jerk‖ at every run of 4 consecutive samples: 6 × the third divided difference (exact for
    the cubic through them; Δ³q / h³ on a uniform grid). Times must increase strictly."""
    t = np.asarray(times, float)
    Q = np.atleast_2d(np.asarray(Q, float))
    if len(t) != len(Q):
        raise ValueError(f"times ({len(t)}) and Q ({len(Q)}) differ in length")
    if len(t) < 4:
        return np.zeros(0)
    if np.any(np.diff(t) <= 0):
        raise ValueError("jerk_norms needs strictly increasing times")
    d1 = np.diff(Q, axis=0) / np.diff(t)[:, None]
    d2 = np.diff(d1, axis=0) / (t[2:] - t[:-2])[:, None]
    d3 = np.diff(d2, axis=0) / (t[3:] - t[:-3])[:, None]
    return 6.0 * np.linalg.norm(d3, axis=1)


def paper_measure(
    path: np.ndarray, vmax: np.ndarray | float, n_points: int | None = None
) -> PaperMeasure:
    """Execution time and max jerk of `path` under the max-velocity law (module docstring).

    `n_points`: the grid (the optimiser's waypoint count); a path with fewer points is subdivided
    to it first. None: the path's own points. Compiled (`_measure`: every segment of every
    episode is measured); `tests/test_measure.py` checks it against `subdivide`, `vmax_times` and
    `jerk_norms`."""
    path = np.ascontiguousarray(np.atleast_2d(np.asarray(path, float)))
    v = _vmax(vmax, path.shape[1])
    if n_points is not None and int(n_points) < 2:
        raise ValueError(f"n_points must be >= 2, got {n_points}")
    t_end, jerk, points = _measure(path, v, -1 if n_points is None else int(n_points))
    return PaperMeasure(float(t_end), float(jerk), int(points))


@njit(cache=True)
def _measure(path, vmax, n_points):
    """(execution time, max jerk, points) of the law on `path`: `dedupe_path`, `subdivide` to
    n_points (< 0: none), `vmax_times`, the max of `jerk_norms`."""
    d = path.shape[1]
    keep = np.ones(len(path), dtype=np.bool_)
    for i in range(1, len(path)):
        gap = 0.0
        for j in range(d):
            gap = max(gap, abs(path[i, j] - path[i - 1, j]))
        keep[i] = gap > 1e-9
    P = path[keep].copy()
    if len(P) and not np.array_equal(P[-1], path[-1]):
        P[-1] = path[-1]
    m = len(P) - 1
    if m >= 1 and 0 < len(P) < n_points:
        dt = np.empty(m)
        for i in range(m):
            dt[i] = 0.0
            for j in range(d):
                dt[i] = max(dt[i], abs(P[i + 1, j] - P[i, j]) / vmax[j])
        extra = n_points - len(P)
        total = dt.sum()
        share = extra * dt / total if total > 0 else np.full(m, extra / m)
        k = np.floor(share).astype(np.int64)
        rest = extra - k.sum()
        if rest > 0:
            order = np.argsort(-(share - k), kind="mergesort")
            for r in range(rest):
                k[order[r]] += 1
        Q = np.empty((n_points, d))
        Q[0] = P[0]
        c = 1
        for i in range(m):
            for f in range(1, k[i] + 2):
                Q[c] = P[i] + (f / (k[i] + 1)) * (P[i + 1] - P[i])
                c += 1
        P = Q
    n = len(P)
    t = np.zeros(n)
    for i in range(1, n):
        step = 0.0
        for j in range(d):
            step = max(step, abs(P[i, j] - P[i - 1, j]) / vmax[j])
        t[i] = t[i - 1] + step
    jerk = 0.0
    if n >= 4:
        d1 = np.empty((n - 1, d))
        for i in range(n - 1):
            for j in range(d):
                d1[i, j] = (P[i + 1, j] - P[i, j]) / (t[i + 1] - t[i])
        for i in range(n - 3):
            norm = 0.0
            for j in range(d):
                a = (d1[i + 1, j] - d1[i, j]) / (t[i + 2] - t[i])
                b = (d1[i + 2, j] - d1[i + 1, j]) / (t[i + 3] - t[i + 1])
                norm += (6.0 * (b - a) / (t[i + 3] - t[i])) ** 2
            jerk = max(jerk, np.sqrt(norm))
    return t[-1] if n else 0.0, jerk, n


def sampled_max_jerk(path: np.ndarray, vmax: np.ndarray | float, rate: float) -> float:
    """Max jerk of the same law sampled uniformly at `rate` Hz (third differences): what the
    measure would read if it sampled the law instead of its waypoints. It grows as rate² at every
    corner (module docstring); kept to show that dependence, not as a measure."""
    path = dedupe_path(np.atleast_2d(np.asarray(path, float)))
    t = vmax_times(path, vmax)
    if len(t) < 2:
        return 0.0
    ts = np.arange(0.0, t[-1], 1.0 / rate)
    Q = np.column_stack([np.interp(ts, t, path[:, j]) for j in range(path.shape[1])])
    if len(Q) < 4:
        return 0.0
    return float((np.linalg.norm(np.diff(Q, n=3, axis=0), axis=1) * rate**3).max())
