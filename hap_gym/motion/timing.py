"""Time parameterisation of joint-space paths and the paper's jerk metric.

Both retimers return samples on a uniform grid t_k = k / rate (default 250 Hz) that starts and ends
at rest; the last sample is exactly the path's end, so `times[-1]` is the execution time.

TOPP-RA is time-optimal at the velocity and acceleration limits: its acceleration switches
between the limits within about one interval of its grid, so the max jerk of its output is set
by the grid more than by the path. Measured on 20 bookshelf-ur5 optimiser paths: median max jerk
1,238 / 2,319 / 3,611 / 3,764 rad/s³ with 50 / 100 / 200 / 400 grid points, at the same median
execution time (1.23 / 1.20 / 1.20 / 1.19 s). A minimum-jerk time law on the same spline was
tried instead: its max jerk is mostly the law's own 60 L/T³ at the ends (a median of about
160 rad/s³ with straight and with roadmap seeds alike; a kinked and a smooth test path of one
length came within 4 % of each other), and moves took 2.2x longer, so it was not kept.
"""

from __future__ import annotations

import logging
from functools import lru_cache

import numpy as np

DEFAULT_RATE_HZ = 250.0


def dedupe_path(path: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Drop consecutive duplicate waypoints (zero-length steps break arc-length parameters)."""
    path = np.atleast_2d(np.asarray(path, float))
    if len(path) < 2:
        return path
    keep = np.r_[True, np.abs(np.diff(path, axis=0)).max(axis=1) > tol]
    out = path[keep]
    if not np.array_equal(out[-1], path[-1]):
        out[-1] = path[-1]
    return out


def _limits(lim: np.ndarray | float, dof: int, name: str) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(lim, float), (dof,)).copy()
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"{name} limits must be positive and finite, got {arr}")
    return arr


def _rest(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.zeros(1), np.atleast_2d(q).copy()


@lru_cache(maxsize=8)
def _toppra_constraints(vmax: tuple[float, ...], amax: tuple[float, ...]) -> list:
    """toppra's joint velocity and acceleration constraints (they hold only the limits; building
    them took about a fifth of a retiming, so they are made once per pair of limits)."""
    import toppra.constraint as constraint

    return [
        constraint.JointVelocityConstraint(np.c_[-np.array(vmax), np.array(vmax)]),
        constraint.JointAccelerationConstraint(
            np.c_[-np.array(amax), np.array(amax)],
            discretization_scheme=constraint.DiscretizationType.Interpolation,
        ),
    ]


def retime_toppra(
    path: np.ndarray,
    vmax: np.ndarray | float,
    amax: np.ndarray | float,
    rate: float = DEFAULT_RATE_HZ,
    gridpoints: int = 100,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Time-optimal retiming (TOPP-RA) of the cubic spline through `path` at |q̇| ≤ vmax, |q̈| ≤ amax.

    The geometric path is toppra's not-a-knot cubic spline over C-space arc length, so it passes
    through every waypoint but may bulge between them: callers must validate the samples. The
    spline toppra fits to the parameterisation can exceed the limits slightly between grid points;
    the result is uniformly slowed down until the sampled analytic velocities and accelerations
    are within the limits. Returns (times (N,), Q (N, dof)) or None if toppra fails.
    """
    import toppra as ta
    import toppra.algorithm as algo

    logging.getLogger("toppra").setLevel(logging.WARNING)
    path = dedupe_path(path)
    dof = path.shape[1]
    vmax, amax = _limits(vmax, dof, "velocity"), _limits(amax, dof, "acceleration")
    if len(path) < 2:
        return _rest(path[0])
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]
    try:
        geo = ta.SplineInterpolator(s, path)
        cons = _toppra_constraints(tuple(vmax), tuple(amax))
        grid = np.linspace(0.0, s[-1], max(int(gridpoints), len(path)) + 1)
        inst = algo.TOPPRA(cons, geo, gridpoints=grid, parametrizer="ParametrizeSpline")
        traj = inst.compute_trajectory(0.0, 0.0)
    except Exception:  # toppra raises assorted errors on degenerate input
        return None
    if traj is None or not np.isfinite(traj.duration) or traj.duration <= 0:
        return None
    dur = float(traj.duration)
    dt = 1.0 / rate
    scale = 1.0
    for _ in range(10):
        n = max(1, int(np.ceil(dur * scale / dt)))
        scale = n * dt / dur
        tau = np.linspace(0.0, dur, n + 1)
        vel = np.abs(traj(tau, 1)) / scale
        acc = np.abs(traj(tau, 2)) / scale**2
        ratio = max(float((vel / vmax).max()), float(np.sqrt((acc / amax).max())))
        if ratio <= 1.0 + 1e-9:
            break
        scale *= ratio * (1.0 + 1e-6)
    times = np.arange(n + 1) * dt
    Q = traj(tau)
    Q[0], Q[-1] = path[0], path[-1]
    return times, Q


def _collinear_reduce(path: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Drop interior vertices where the path keeps its direction (the retimer stops at vertices)."""
    if len(path) < 3:
        return path
    d = np.diff(path, axis=0)
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    turn = np.linalg.norm(u[1:] - u[:-1], axis=1) > tol
    return path[np.r_[True, turn, True]]


def retime_simple(
    path: np.ndarray,
    vmax: np.ndarray | float,
    amax: np.ndarray | float,
    rate: float = DEFAULT_RATE_HZ,
) -> tuple[np.ndarray, np.ndarray]:
    """Fast stop-at-every-vertex retiming: a trapezoidal velocity profile on each straight piece.

    Every sample lies on the piecewise-linear path, so a dense check of the path covers the
    trajectory. Each piece is traversed in minimum time with all joints synchronised, at rest at
    both ends, with |q̇| ≤ vmax and |q̈| ≤ amax exactly. Returns (times (N,), Q (N, dof)).
    """
    path = _collinear_reduce(dedupe_path(path))
    dof = path.shape[1]
    vmax, amax = _limits(vmax, dof, "velocity"), _limits(amax, dof, "acceleration")
    if len(path) < 2:
        return _rest(path[0])
    d = np.diff(path, axis=0)
    ad = np.abs(d)
    with np.errstate(divide="ignore"):
        vu = np.min(np.where(ad > 0, vmax / ad, np.inf), axis=1)
        au = np.min(np.where(ad > 0, amax / ad, np.inf), axis=1)
    tri = vu * vu / au >= 1.0
    ta_ = np.where(tri, np.sqrt(1.0 / au), vu / au)
    vpk = np.where(tri, au * ta_, vu)
    dur = np.where(tri, 2.0 * ta_, 1.0 / vu + vu / au)
    total = float(dur.sum())
    dt = 1.0 / rate
    n = max(1, int(np.ceil(total / dt)))
    scale = n * dt / total
    dur, ta_, vpk, au = dur * scale, ta_ * scale, vpk / scale, au / scale**2
    starts = np.r_[0.0, np.cumsum(dur)[:-1]]
    times = np.arange(n + 1) * dt
    seg = np.clip(np.searchsorted(starts, times, side="right") - 1, 0, len(d) - 1)
    t = np.clip(times - starts[seg], 0.0, dur[seg])
    a, tA, v, T = au[seg], ta_[seg], vpk[seg], dur[seg]
    u_acc = 0.5 * a * t * t
    u_cru = 0.5 * a * tA * tA + v * (t - tA)
    u_dec = 1.0 - 0.5 * a * (T - t) ** 2
    u = np.where(t < tA, u_acc, np.where(t <= T - tA, u_cru, u_dec))
    u = np.clip(u, 0.0, 1.0)
    Q = path[seg] + u[:, None] * d[seg]
    Q[-1] = path[-1]
    return times, Q


def max_jerk(times: np.ndarray, Q: np.ndarray) -> float:
    """Max over samples of ‖joint-jerk vector‖ by third finite differences (Δ³q / dt³).

    Needs uniformly spaced samples (what the retimers return). Each third difference is the jerk at
    the centre of its 4-sample stencil; fewer than 4 samples give 0.
    """
    times = np.asarray(times, float)
    Q = np.atleast_2d(np.asarray(Q, float))
    if len(times) != len(Q):
        raise ValueError(f"times ({len(times)}) and Q ({len(Q)}) differ in length")
    if len(times) < 4:
        return 0.0
    steps = np.diff(times)
    dt = float(np.median(steps))
    if dt <= 0 or np.max(np.abs(steps - dt)) > 1e-6 * max(dt, 1e-12) + 1e-12:
        raise ValueError("max_jerk needs uniformly spaced, increasing sample times")
    j = np.diff(Q, n=3, axis=0) / dt**3
    return float(np.linalg.norm(j, axis=1).max())


def finite_difference_limits(times: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint max |velocity| and |acceleration| of samples by finite differences."""
    dt = float(np.median(np.diff(times))) if len(times) > 1 else 1.0
    v = np.abs(np.diff(Q, axis=0)) / dt if len(Q) > 1 else np.zeros((1, Q.shape[1]))
    a = np.abs(np.diff(Q, n=2, axis=0)) / dt**2 if len(Q) > 2 else np.zeros((1, Q.shape[1]))
    return v.max(axis=0), a.max(axis=0)
