"""A toy CollisionModel: a round point robot in R^dof among spheres and axis-aligned boxes.

Distances and gradients are analytic, so the motion pipeline can be tested without PyBullet.
"""

from __future__ import annotations

import numpy as np


class PointRobot:
    """Point robot of radius `radius` in the box [lower, upper] ⊂ R^dof.

    Obstacles: spheres (center, radius) and axis-aligned boxes (center, half extents). The signed
    distance of a configuration to an obstacle is the obstacle's SDF minus the robot radius.
    """

    def __init__(
        self,
        dof: int = 2,
        lower: float | np.ndarray = -1.0,
        upper: float | np.ndarray = 1.0,
        spheres: list[tuple[np.ndarray, float]] | None = None,
        boxes: list[tuple[np.ndarray, np.ndarray]] | None = None,
        radius: float = 0.0,
        vmax: float = 1.0,
        amax: float = 4.0,
    ) -> None:
        self.dof = dof
        self.lower = np.broadcast_to(np.asarray(lower, float), (dof,)).copy()
        self.upper = np.broadcast_to(np.asarray(upper, float), (dof,)).copy()
        sph = spheres or []
        self.sph_c = np.array([np.asarray(c, float) for c, _ in sph]).reshape(-1, dof)
        self.sph_r = np.array([r for _, r in sph], dtype=float)
        bx = boxes or []
        self.box_c = np.array([np.asarray(c, float) for c, _ in bx]).reshape(-1, dof)
        self.box_h = np.array([np.asarray(h, float) for _, h in bx]).reshape(-1, dof)
        self.radius = radius
        self.vmax = np.full(dof, vmax)
        self.amax = np.full(dof, amax)
        self.n_valid_calls = 0
        self.n_distance_calls = 0

    def _sdf(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distances (B, n_obs) and gradients (B, n_obs, dof) to every obstacle."""
        Q = np.atleast_2d(np.asarray(Q, float))
        ds, gs = [], []
        if len(self.sph_r):
            v = Q[:, None, :] - self.sph_c[None]
            n = np.linalg.norm(v, axis=-1)
            safe = np.where(n > 1e-12, n, 1.0)
            g = np.where((n > 1e-12)[..., None], v / safe[..., None], 0.0)
            g[n <= 1e-12, 0] = 1.0
            ds.append(n - self.sph_r[None])
            gs.append(g)
        if len(self.box_h):
            p = Q[:, None, :] - self.box_c[None]
            e = np.abs(p) - self.box_h[None]
            pos = np.maximum(e, 0.0)
            out = np.linalg.norm(pos, axis=-1)
            emax = e.max(axis=-1)
            sgn = np.where(p >= 0.0, 1.0, -1.0)
            g_out = sgn * pos / np.where(out > 0, out, 1.0)[..., None]
            k = e.argmax(axis=-1)
            g_in = np.zeros_like(p)
            np.put_along_axis(g_in, k[..., None], np.take_along_axis(sgn, k[..., None], -1), -1)
            inside = out <= 0.0
            ds.append(np.where(inside, emax, out))
            gs.append(np.where(inside[..., None], g_in, g_out))
        if not ds:
            return np.zeros((len(Q), 0)), np.zeros((len(Q), 0, self.dof))
        return np.concatenate(ds, axis=1) - self.radius, np.concatenate(gs, axis=1)

    def are_valid(self, Q: np.ndarray) -> np.ndarray:
        """Within limits and strictly outside every obstacle."""
        self.n_valid_calls += 1
        Q = np.atleast_2d(np.asarray(Q, float))
        ok = np.all((Q >= self.lower) & (Q <= self.upper), axis=1)
        d, _ = self._sdf(Q)
        if d.shape[1]:
            ok &= d.min(axis=1) > 0.0
        return ok

    def distance_terms(
        self, Q: np.ndarray, margin: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rows (waypoint index, signed distance, gradient) for obstacles closer than `margin`."""
        self.n_distance_calls += 1
        d, g = self._sdf(Q)
        wi, oi = np.nonzero(d < margin)
        return wi.astype(int), d[wi, oi], g[wi, oi]


def wall_world() -> PointRobot:
    """2-dof world with a thin vertical board across the straight line (-0.8,0)→(0.8,0).

    The board spans y ∈ [-0.4, 0.7] and is 0.04 thick: thinner than the waypoint spacing (so
    waypoint-only checks would tunnel through it) but thicker than the 0.02 validation resolution.
    """
    return PointRobot(dof=2, boxes=[(np.array([0.0, 0.15]), np.array([0.02, 0.55]))])


def disc_world() -> PointRobot:
    """2-dof world with one disc slightly off the straight line (-0.8,0)→(0.8,0)."""
    return PointRobot(dof=2, spheres=[(np.array([0.0, 0.05]), 0.2)], radius=0.02)
