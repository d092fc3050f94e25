"""TrajOpt-style sequential convex trajectory optimisation (Schulman et al., 2014) on a QP solver.

The trajectory is T waypoints (start and goal fixed). Each convex subproblem is the QP

    min  w_v Σ‖q_{i+1} − q_i‖² + w_a Σ‖q_{i+1} − 2q_i + q_{i−1}‖² + μ Σ_r t_r
    s.t. lower ≤ q_i ≤ upper,  |q_i − q̄_i| ≤ Δ          (joint limits ∩ box trust region)
         t_r ≥ d_safe − d_r(q̄) − ∇d_r · (q_p − q̄_p)    (linearised hinge, L1 penalty via slacks)
         t_r ≥ 0,

where every collision row r belongs to a collision point p: a waypoint or an intermediate point
(1 − α) q_i + α q_{i+1} between two waypoints, so that thin obstacles between waypoints are seen
and both neighbours are pushed. Steps are accepted by the ratio of true to model merit improvement;
the trust region grows on acceptance and shrinks on rejection; the penalty μ is multiplied (×10 by
default, up to a maximum) until every hinge is satisfied.

Each QP is solved by DAQP (dense dual active set, hinge rows as soft constraints: `_DenseQP`)
or, on request, OSQP (sparse ADMM with explicit slacks; its sparsity pattern is fixed for a segment,
so it is set up once and updated in place: `_QP`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

import daqp
import numpy as np
import osqp
import scipy.sparse as sp
from numba import njit

from hap_gym.config.motion import TrajOptSpec
from hap_gym.motion.model import CollisionModel

# --- path utilities -------------------------------------------------------------------------------


def path_length(path: np.ndarray) -> float:
    """C-space length: sum of the L2 norms of the joint steps."""
    path = np.atleast_2d(np.asarray(path, float))
    if len(path) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def resample_path(path: np.ndarray, n: int) -> np.ndarray:
    """`n` points equally spaced by C-space arc length along the polyline `path` (ends kept)."""
    path = np.atleast_2d(np.asarray(path, float))
    if n < 2:
        raise ValueError("need at least 2 waypoints")
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    if len(path) < 2 or s[-1] <= 0.0:
        return np.repeat(path[:1], n, axis=0)
    target = np.linspace(0.0, s[-1], n)
    k = np.clip(np.searchsorted(s, target, side="right") - 1, 0, len(seg) - 1)
    frac = np.divide(target - s[k], seg[k], out=np.zeros(n), where=seg[k] > 0)
    out = path[k] + np.clip(frac, 0.0, 1.0)[:, None] * (path[k + 1] - path[k])
    out[0], out[-1] = path[0], path[-1]
    return out


def _densify_params(
    path: np.ndarray, resolution: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Dense points of the polyline with, for each, its segment index and fraction along it."""
    if resolution <= 0:
        raise ValueError("resolution must be positive")
    d = np.diff(path, axis=0)
    n = np.maximum(1, np.ceil(np.abs(d).max(axis=1) / resolution - 1e-9).astype(int))
    seg = np.repeat(np.arange(len(d)), n)
    first = np.r_[0, np.cumsum(n)[:-1]]
    frac = (np.arange(n.sum()) - np.repeat(first, n)) / np.repeat(n, n)
    pts = np.vstack([path[seg] + frac[:, None] * d[seg], path[-1:]])
    return pts, np.r_[seg, len(d) - 1], np.r_[frac, 1.0]


def densify(path: np.ndarray, resolution: float) -> np.ndarray:
    """The polyline `path` with points inserted so that no joint moves more than `resolution`
    between consecutive points. All original vertices are kept."""
    path = np.atleast_2d(np.asarray(path, float))
    if len(path) < 2:
        return path.copy()
    return _densify_params(path, resolution)[0]


# --- optimiser ------------------------------------------------------------------------------------


@dataclass
class TrajOptResult:
    """Outcome of one optimisation.

    `success`: every hinge satisfied within `constraint_tol` (and, if `validation_resolution` was
    set, the dense check passed). `iterations` counts QP solves; `status` is one of converged,
    penalty_limit, iteration_limit, time_limit, tunnelling.
    """

    success: bool
    waypoints: np.ndarray
    iterations: int
    time_s: float
    status: str
    penalty: float
    max_violation: float
    min_distance: float
    n_distance_queries: int
    substeps: int
    densely_validated: bool = False


class _Points:
    """Collision points: p is (1 − α_p) q_{ia_p} + α_p q_{ia_p + 1}.

    Interior waypoints (α = 0), S evenly spaced points inside every interval, and any extra
    (interval, α) points added by refinement. Near the fixed ends the safety margin ramps down
    (over `endpoint_ramp` intervals) because goals often sit close to obstacles.
    """

    def __init__(
        self, T: int, S: int, s: TrajOptSpec, extra: tuple[np.ndarray, np.ndarray] | None
    ) -> None:
        wp = np.arange(1, T - 1)
        iv = np.repeat(np.arange(T - 1), S)
        alpha = np.tile(np.arange(1, S + 1) / (S + 1), T - 1)
        ex_i, ex_a = extra if extra is not None else (np.zeros(0, np.int64), np.zeros(0))
        self.ia = np.r_[wp, iv, ex_i].astype(np.int64)
        self.ib = self.ia + 1
        self.wb = np.r_[np.zeros(len(wp)), alpha, ex_a]
        self.wa = 1.0 - self.wb
        tau = self.ia + self.wb
        to_end = np.minimum(tau, (T - 1) - tau)
        ramp = np.clip(to_end / s.endpoint_ramp, 0.0, 1.0) if s.endpoint_ramp > 0 else 1.0
        self.n = len(self.ia)
        self.dsafe = s.safety_margin * ramp * np.ones(self.n)

    def at(self, X: np.ndarray) -> np.ndarray:
        return self.wa[:, None] * X[self.ia] + self.wb[:, None] * X[self.ib]


class _Linearisation:
    """Distances and gradients at one trajectory: the K closest contacts of every point.

    Rows whose gradient norm is below `min_gradient` are dropped: their distance (nearly) does not
    depend on the joints (e.g. a base link resting on its pedestal, two wrist links that are always
    close), so no step can fix them and keeping them would only drive the penalty to its limit.
    Real collisions among them are still caught by the dense validity check.
    """

    __slots__ = ("Qp", "pt", "rank", "d", "g", "counts")

    def __init__(
        self,
        model: CollisionModel,
        pts: _Points,
        X: np.ndarray,
        margin: float,
        K: int,
        min_gradient: float,
    ) -> None:
        self.Qp = pts.at(X)
        idx, d, g = model.distance_terms(self.Qp, margin)
        idx = np.asarray(idx, dtype=np.int64)
        d = np.asarray(d, float)
        g = np.asarray(g, float).reshape(len(idx), X.shape[1])
        if min_gradient > 0 and len(idx):
            live = np.linalg.norm(g, axis=1) >= min_gradient
            idx, d, g = idx[live], d[live], g[live]
        order = np.lexsort((d, idx))
        idx, d, g = idx[order], d[order], g[order]
        rank = np.arange(len(idx)) - np.searchsorted(idx, idx, side="left")
        keep = rank < K
        self.pt, self.rank, self.d, self.g = idx[keep], rank[keep], d[keep], g[keep]
        self.counts = np.bincount(self.pt, minlength=pts.n)

    def hinge(self, pts: _Points) -> np.ndarray:
        return np.maximum(0.0, pts.dsafe[self.pt] - self.d)

    def predicted_hinge(self, pts: _Points, Qp_new: np.ndarray) -> np.ndarray:
        """Hinge of the linearised distances at new collision-point positions."""
        step = Qp_new[self.pt] - self.Qp[self.pt]
        return np.maximum(0.0, pts.dsafe[self.pt] - self.d - np.einsum("rj,rj->r", self.g, step))


@lru_cache(maxsize=32)
def _smoothness_hessian(
    T: int, dof: int, w_v: float, w_a: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Upper triangle (rows, cols, values) of 2·(w_v D1ᵀD1 + w_a D2ᵀD2) ⊗ I_dof."""
    L = np.zeros((T, T))
    i = np.arange(T - 1)
    np.add.at(L, (i, i), w_v)
    np.add.at(L, (i + 1, i + 1), w_v)
    np.add.at(L, (i, i + 1), -w_v)
    np.add.at(L, (i + 1, i), -w_v)
    if w_a > 0 and T >= 3:
        c = np.array([1.0, -2.0, 1.0])
        k = np.arange(T - 2)
        for a in range(3):
            for b in range(3):
                np.add.at(L, (k + a, k + b), w_a * c[a] * c[b])
    ra, rb = np.nonzero(np.triu(L))
    j = np.arange(dof)
    rows = (ra[:, None] * dof + j).ravel()
    cols = (rb[:, None] * dof + j).ravel()
    return rows, cols, np.repeat(2.0 * L[ra, rb], dof)


OSQP_SETTINGS: dict = dict(
    verbose=False,
    eps_abs=1e-4,
    eps_rel=1e-4,
    polishing=True,
    max_iter=10000,
    check_termination=10,
    adaptive_rho_interval=25,  # a fixed interval: OSQP's default (0) adapts on wall-clock time
)
_OK = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)


class _QP:
    """The OSQP problem for one allocation of hinge rows; set up once, then updated in place.

    Variables: all T·dof joint values (start/goal pinned by equal bounds), one slack t per hinge
    row, stored scaled as s = c·t (c = `slack_scale`). Each slack costs μ t + ½ κ μ t² (κ =
    `slack_quadratic`): still an exact L1 penalty near feasibility, but strongly convex in t.
    Both changes are for OSQP: on UR5 bookshelf and toy QPs, ADMM needed about 10x (UR5) and
    1.5x (toy) fewer iterations than with the plain L1 slack. The merit function that accepts
    or rejects steps is the plain L1 one.
    Rows: identity on q (limits ∩ trust region), hinge rows, slack ≥ 0. `alloc[p]` hinge rows
    belong to collision point p; unused rows get l = −∞.
    """

    def __init__(self, T: int, dof: int, pts: _Points, alloc: np.ndarray, s: TrajOptSpec):
        self.T, self.dof, self.alloc = T, dof, alloc
        self.row_pt = np.repeat(np.arange(pts.n), alloc)
        self.offset = np.r_[0, np.cumsum(alloc)[:-1]]
        R = len(self.row_pt)
        nq = T * dof
        self.R, self.nq, self.n, self.m = R, nq, nq + R, nq + 2 * R
        j = np.arange(dof)
        ca = (pts.ia[self.row_pt][:, None] * dof + j).ravel()
        cb = (pts.ib[self.row_pt][:, None] * dof + j).ravel()
        rr = np.repeat(nq + np.arange(R), dof)
        rows = np.r_[np.arange(nq), rr, rr, nq + np.arange(R), nq + R + np.arange(R)]
        cols = np.r_[np.arange(nq), ca, cb, nq + np.arange(R), nq + np.arange(R)]
        self.perm = np.lexsort((rows, cols))  # CSC order (column, row) of the entries
        self.indices = rows[self.perm].astype(np.int64)
        self.indptr = np.r_[0, np.cumsum(np.bincount(cols, minlength=self.n))].astype(np.int64)
        self.wa_r = pts.wa[self.row_pt][:, None]
        self.wb_r = pts.wb[self.row_pt][:, None]
        self.dsafe = pts.dsafe[self.row_pt]
        pr, pc, pv = _smoothness_hessian(T, dof, s.w_velocity, s.w_acceleration)
        rs = nq + np.arange(R)
        self.P = sp.csc_matrix(
            (np.r_[pv, np.ones(R)], (np.r_[pr, rs], np.r_[pc, rs])), shape=(self.n, self.n)
        )
        self.P_slack_idx = np.arange(len(pv), len(pv) + R)  # slack diagonals come last in CSC
        self.slack_scale = float(s.slack_scale)
        self.slack_quadratic = float(s.slack_quadratic)
        self.mu: float | None = None
        self.solver: osqp.OSQP | None = None

    def fits(self, lin: _Linearisation) -> bool:
        return bool(np.all(lin.counts <= self.alloc))

    def _rows(self, lin: _Linearisation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distances D (R,), gradients G (R, dof) and points Qp (R, dof) of the hinge rows."""
        D = np.full(self.R, np.inf)
        G = np.zeros((self.R, self.dof))
        slot = self.offset[lin.pt] + lin.rank
        D[slot] = lin.d
        G[slot] = lin.g
        return D, G, lin.Qp[self.row_pt]

    def solve(
        self,
        X: np.ndarray,
        lin: _Linearisation,
        delta: float,
        mu: float,
        lower: np.ndarray,
        upper: np.ndarray,
    ) -> np.ndarray | None:
        """Minimise the convexified problem around X; the new waypoints, or None on failure."""
        D, G, Qr = self._rows(lin)
        lo = np.maximum(lower, X - delta)
        hi = np.minimum(upper, X + delta)
        lo[0] = hi[0] = X[0]
        lo[-1] = hi[-1] = X[-1]
        rhs = self.dsafe - D + np.einsum("rj,rj->r", G, Qr)
        l_hinge = np.where(np.isfinite(D), rhs, -np.inf)
        zeros_R, inf_R = np.zeros(self.R), np.full(self.R, np.inf)
        lvec = np.r_[lo.ravel(), l_hinge, zeros_R]
        uvec = np.r_[hi.ravel(), inf_R, inf_R]
        c = self.slack_scale
        qvec = np.r_[np.zeros(self.nq), np.full(self.R, mu / c)]
        ones_R = np.ones(self.R)
        Ax = np.concatenate(
            [
                np.ones(self.nq),
                (self.wa_r * G).ravel(),
                (self.wb_r * G).ravel(),
                ones_R / c,
                ones_R,
            ]
        )[self.perm]
        p_slack = np.full(self.R, self.slack_quadratic * mu / c**2)
        if self.solver is None:
            A = sp.csc_matrix((Ax, self.indices, self.indptr), shape=(self.m, self.n))
            P = self.P.copy()
            P.data[self.P_slack_idx] = p_slack
            self.solver = osqp.OSQP()
            self.solver.setup(P, qvec, A, lvec, uvec, **OSQP_SETTINGS)
        else:
            self.solver.update(q=qvec, l=lvec, u=uvec, Ax=Ax)
            if mu != self.mu and self.R:
                self.solver.update(Px=p_slack, Px_idx=self.P_slack_idx)
        self.mu = mu
        res = self.solver.solve(raise_error=False)
        if res.info.status_val not in _OK or res.x is None:
            return None
        Xn = np.clip(np.array(res.x[: self.nq]).reshape(self.T, self.dof), lo, hi)
        Xn[0], Xn[-1] = X[0], X[-1]
        return Xn


@lru_cache(maxsize=32)
def _dense_smoothness(T: int, dof: int, w_v: float, w_a: float) -> tuple[np.ndarray, np.ndarray]:
    """The smoothness Hessian split into interior × interior and interior × end blocks (the
    start and goal are constants, so they leave the variables)."""
    r, c, v = _smoothness_hessian(T, dof, w_v, w_a)
    P = np.zeros((T * dof, T * dof))
    P[r, c] = v
    P = P + np.triu(P, 1).T
    inner = np.arange(dof, (T - 1) * dof)
    ends = np.r_[np.arange(dof), np.arange((T - 1) * dof, T * dof)]
    return P[np.ix_(inner, inner)].copy(), P[np.ix_(inner, ends)].copy()


_DAQP_ACTIVE_LOWER = 1 | 2  # DAQP sense bits: active, at the lower bound
_DAQP_SOFT = 8
_DAQP_INF = 1e30


class _DenseQP:
    """The convexified problem as a dense QP for DAQP (a dual active-set solver, the default).

    Variables are the interior waypoints only; every hinge row is a DAQP soft constraint whose
    violation t costs μ t + ½ κ μ t² (linear weight μ, reciprocal quadratic weight 1/(κμ)),
    which is the slack formulation of `_QP` without the slack variables (tested to give the
    same solution). The Hessian is the constant smoothness block, rows predicted violated start
    in the active set. On bookshelf-ur5 segments (84 variables, about 60 rows) updating and
    solving took about 0.8 ms in profiles, against 1-20 ms for OSQP, whose ADMM needed 100-350
    iterations, more once μ is large.
    """

    def __init__(self, T: int, dof: int, pts: _Points, s: TrajOptSpec) -> None:
        self.T, self.dof, self.pts = T, dof, pts
        self.ni = (T - 2) * dof
        self.P_ii, self.P_ie = _dense_smoothness(T, dof, s.w_velocity, s.w_acceleration)
        self.kappa = float(s.slack_quadratic)
        self.model: daqp.Model | None = None
        self.cap = 0  # hinge rows the DAQP workspace holds; unused rows have no lower bound
        self.mu: float | None = None
        # the problem data DAQP reads, rewritten in place at every solve (sized with `cap`)
        self.A = np.zeros((0, self.ni))
        self.sense = np.zeros(0, dtype=np.int32)
        self.bupper = np.zeros(0)
        self.blower = np.zeros(0)
        self.lin: _Linearisation | None = None  # the rows A holds

    def solve(
        self,
        X: np.ndarray,
        lin: _Linearisation,
        delta: float,
        mu: float,
        lower: np.ndarray,
        upper: np.ndarray,
    ) -> np.ndarray | None:
        """Minimise the convexified problem around X; the new waypoints, or None on failure.
        The DAQP workspace is set up once per capacity of hinge rows and updated in place."""
        T, dof, ni, pts = self.T, self.dof, self.ni, self.pts
        R = len(lin.d)
        setup = self.model is None or R > self.cap
        if setup:
            self.cap = max(16, int(1.5 * R))
            m = ni + self.cap
            self.A = np.zeros((self.cap, ni))
            self.sense = np.full(m, _DAQP_SOFT, dtype=np.int32)
            self.bupper = np.full(m, _DAQP_INF)
            self.blower = np.full(m, -_DAQP_INF)
        A, sense, bupper, blower = self.A, self.sense, self.bupper, self.blower
        lo, hi = blower[:ni], bupper[:ni]
        np.maximum(lower, X[1:-1] - delta, out=lo.reshape(T - 2, dof))
        np.minimum(upper, X[1:-1] + delta, out=hi.reshape(T - 2, dof))
        if not setup and lin is self.lin:
            # a rejected step: the same rows, a smaller trust box; DAQP keeps its last active
            # set as the warm start
            self.model.update(bupper=bupper, blower=blower)
        else:
            sense[:ni] = 0
            _hinge_rows(
                lin.pt, lin.d, lin.g, lin.Qp, pts.ia, pts.ib, pts.wa, pts.wb, pts.dsafe, X,
                A, blower[ni:], sense[ni:],
            )  # fmt: skip
            if setup:
                self.model = daqp.Model()
                f = self.P_ie @ np.r_[X[0], X[-1]]
                self.model.setup(self.P_ii, f, A, bupper, blower, sense)
            else:
                self.model.update(A=A, bupper=bupper, blower=blower, sense=sense)
        self.lin = lin
        if setup or mu != self.mu:
            m = len(sense)
            big = np.full(m, _DAQP_INF)
            rho = big.copy()
            rho[ni:] = 1.0 / (self.kappa * mu)
            w_lin = np.zeros(m)
            w_lin[ni:] = mu
            self.model.soft_weights(rho_l=rho, w_l=w_lin, rho_u=big, w_u=np.zeros(m))
            self.mu = mu
        x, _, flag, _ = self.model.solve()
        if flag < 1:
            return None
        Xn = X.copy()
        Xn[1:-1] = np.clip(np.asarray(x[:ni]), lo, hi).reshape(T - 2, dof)
        return Xn


@njit(cache=True)
def _hinge_rows(pt, d, g, Qp, ia, ib, wa, wb, dsafe, X, A, lower, sense):
    """The linearised hinge rows for DAQP, in place: row r is A[r] · x ≥ lower[r] over the
    interior waypoints x, from d_r + g_r · (q_p − q_p⁰) ≥ dsafe_p with q_p = wa X[ia] + wb X[ib]
    (terms of the fixed start and goal move to the bound). Rows past R are cleared (no lower
    bound); a row violated at X starts in the active set (`sense` bits), a warm start."""
    R, dof = len(d), X.shape[1]
    T = X.shape[0]
    for r in range(A.shape[0]):
        for c in range(A.shape[1]):
            A[r, c] = 0.0
        sense[r] = _DAQP_SOFT
        lower[r] = -_DAQP_INF
    for r in range(R):
        p = pt[r]
        rhs = dsafe[p] - d[r]
        for j in range(dof):
            rhs += g[r, j] * Qp[p, j]
        at_x = 0.0
        for k in range(2):
            idx = ia[p] if k == 0 else ib[p]
            w = wa[p] if k == 0 else wb[p]
            if 1 <= idx <= T - 2:
                base = (idx - 1) * dof
                for j in range(dof):
                    A[r, base + j] += w * g[r, j]
                    at_x += w * g[r, j] * X[idx, j]
            else:
                for j in range(dof):
                    rhs -= w * g[r, j] * X[idx, j]
        lower[r] = rhs
        if rhs - at_x > 0.0:
            sense[r] = _DAQP_SOFT | _DAQP_ACTIVE_LOWER


def _smooth(X: np.ndarray, s: TrajOptSpec) -> float:
    v = s.w_velocity * float(np.sum(np.diff(X, axis=0) ** 2))
    if s.w_acceleration > 0 and len(X) >= 3:
        v += s.w_acceleration * float(np.sum(np.diff(X, n=2, axis=0) ** 2))
    return v


def _substeps(X: np.ndarray, s: TrajOptSpec) -> int:
    """Intermediate collision points per interval, from the seed's largest joint step."""
    gap = float(np.abs(np.diff(X, axis=0)).max()) if len(X) > 1 else 0.0
    need = int(np.ceil(gap / s.collision_substep - 1e-9)) - 1
    return int(np.clip(need, s.min_substeps, max(s.min_substeps, s.max_substeps)))


def optimize(
    model: CollisionModel,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    seed: np.ndarray | None = None,
    settings: TrajOptSpec | None = None,
) -> TrajOptResult:
    """Optimise a trajectory from q_start to q_goal, seeded with `seed` (a polyline between them,
    resampled by arc length to the waypoint count) or with the straight line."""
    s = settings if settings is not None else TrajOptSpec()
    t0 = time.perf_counter()
    q_start = np.asarray(q_start, float).ravel()
    q_goal = np.asarray(q_goal, float).ravel()
    lower = np.asarray(model.lower, float)
    upper = np.asarray(model.upper, float)
    T, dof = max(3, int(s.n_waypoints)), len(q_start)
    if seed is None:
        X = np.linspace(q_start, q_goal, T)
    else:
        X = resample_path(np.vstack([q_start, np.atleast_2d(seed), q_goal]), T)
    X = np.clip(X, lower, upper)
    X[0], X[-1] = q_start, q_goal

    S = _substeps(X, s)
    K = max(1, int(s.max_contacts_per_point))
    pts = _Points(T, S, s, None)
    margin = max(s.distance_margin, s.safety_margin)
    n_queries = 0

    def linearise(Xc: np.ndarray) -> _Linearisation:
        nonlocal n_queries
        n_queries += 1
        return _Linearisation(model, pts, Xc, margin, K, s.min_gradient_norm)

    def merit_of(Xc: np.ndarray, lc: _Linearisation) -> float:
        return _smooth(Xc, s) + mu * float(lc.hinge(pts).sum())

    mu = s.penalty_initial
    delta = s.trust_region_initial
    lin = linearise(X)
    merit = merit_of(X, lin)
    qp: _QP | _DenseQP | None = None
    it = refinements = 0
    validated = False
    status = "converged"
    extra_i, extra_a = np.zeros(0, np.int64), np.zeros(0)

    while True:
        # -- trust-region SQP at a fixed penalty
        stop = False
        while True:
            if it >= s.max_iterations:
                status, stop = "iteration_limit", True
                break
            if s.time_limit is not None and time.perf_counter() - t0 > s.time_limit:
                status, stop = "time_limit", True
                break
            if s.qp_solver == "daqp":
                if qp is None:
                    qp = _DenseQP(T, dof, pts, s)
            elif qp is None or not qp.fits(lin):
                alloc = lin.counts if qp is None else np.maximum(qp.alloc, lin.counts)
                qp = _QP(T, dof, pts, alloc, s)
            Xn = qp.solve(X, lin, delta, mu, lower, upper)
            it += 1
            if Xn is None:
                delta *= s.trust_shrink
                if delta < s.trust_min:
                    break
                continue
            model_merit = _smooth(Xn, s) + mu * float(lin.predicted_hinge(pts, pts.at(Xn)).sum())
            approx = merit - model_merit
            if approx < s.min_approx_improve or approx < s.min_approx_improve_frac * abs(merit):
                # converged (TrajOpt's test). TrajOpt stops before this last step; it is the
                # local model's solution, so take it if the true merit agrees: in free space it
                # is the exact optimum (the evenly spaced straight line), not one step short
                if approx > 0 and np.abs(Xn - X).max() > 1e-9:
                    lin_n = linearise(Xn)
                    merit_n = merit_of(Xn, lin_n)
                    if merit - merit_n > s.improve_ratio * approx:
                        X, lin, merit = Xn, lin_n, merit_n
                break
            lin_n = linearise(Xn)
            merit_n = merit_of(Xn, lin_n)
            if (merit - merit_n) / approx > s.improve_ratio:
                X, lin, merit = Xn, lin_n, merit_n
                delta = min(delta * s.trust_expand, s.trust_region_max)
            else:
                delta *= s.trust_shrink
                if delta < s.trust_min:
                    break
        if stop:
            break
        # -- satisfied: dense check (and refine); else raise the penalty
        if float(lin.hinge(pts).max(initial=0.0)) <= s.constraint_tol:
            if s.validation_resolution is None:
                status = "converged"
                break
            dense, seg, frac = _densify_params(X, s.validation_resolution)
            bad = ~np.asarray(model.are_valid(dense), bool)
            if not bad.any():
                status, validated = "converged", True
                break
            if refinements >= s.max_refinements:
                status = "tunnelling"
                break
            refinements += 1
            bseg, bfrac = seg[bad], frac[bad]
            first = np.flatnonzero(np.r_[True, bseg[1:] != bseg[:-1]])
            mid = first + np.diff(np.r_[first, len(bseg)]) // 2
            extra_i = np.r_[extra_i, bseg[mid]]
            extra_a = np.r_[extra_a, bfrac[mid]]
            pts = _Points(T, S, s, (extra_i, extra_a))
            qp = None
            lin = linearise(X)
        elif mu * s.penalty_increase > s.penalty_max * (1 + 1e-9):
            status = "penalty_limit"
            break
        else:
            mu *= s.penalty_increase
        delta = max(delta, s.trust_region_initial)
        merit = merit_of(X, lin)

    viol = float(lin.hinge(pts).max(initial=0.0))
    return TrajOptResult(
        success=status == "converged" and viol <= s.constraint_tol,
        waypoints=X,
        iterations=it,
        time_s=time.perf_counter() - t0,
        status=status,
        penalty=mu,
        max_violation=viol,
        min_distance=float(lin.d.min()) if len(lin.d) else float("inf"),
        n_distance_queries=n_queries,
        substeps=S,
        densely_validated=validated,
    )
