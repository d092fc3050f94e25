"""Robot kinematics (pinocchio) and all-solution inverse kinematics.

`Robot` holds the arm's model, limits and its current base pose in the world. Poses are 4x4
homogeneous transforms of the tool tip in the world frame. `Robot.ik` returns *every* distinct valid
configuration within the joint limits (collisions are the world's business):

- UR5: the up-to-8 analytic solutions (`ur-analytic-ik`) and all their 2π-shifted twins inside the
  ±2π limits. Twins share one physical arm pose, so `IKSolutions.group` names the analytic solution
  each row came from: one collision check or FK serves the whole group.
- Sawyer (7 DOF): damped least squares from a fixed, seeded set of restarts, run batched over many
  poses at once in numpy, then deduplicated and verified. It samples the self-motion manifold.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from numba import njit

from hap_gym.config.spec import EnvSpec, IKSpec

TWO_PI = 2.0 * np.pi


def pose_from_xyz_rpy(xyz, rpy) -> np.ndarray:
    """4x4 transform from a position and roll-pitch-yaw (extrinsic x, y, z)."""
    T = np.eye(4)
    T[:3, :3] = pin.rpy.rpyToMatrix(*map(float, rpy))
    T[:3, 3] = xyz
    return T


def base_transform(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    return pose_from_xyz_rpy((x, y, z), (0.0, 0.0, yaw))


def rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Geodesic angle between rotation matrices (batched over leading axes)."""
    # chord form: accurate near zero, where arccos((tr - 1) / 2) loses half the digits
    chord = np.sqrt(np.sum((Ra - Rb) ** 2, axis=(-2, -1))) / (2.0 * np.sqrt(2.0))
    return 2.0 * np.arcsin(np.clip(chord, 0.0, 1.0))


@dataclass
class IKSolutions:
    """All IK solutions of a batch of poses, as CSR rows.

    `configs[offsets[i]:offsets[i+1]]` are the solutions of pose i; `group[j]` identifies the
    physical arm pose of row j (2π twins share a group), unique across the whole batch.
    """

    configs: np.ndarray
    offsets: np.ndarray
    group: np.ndarray

    def __len__(self) -> int:
        return len(self.offsets) - 1

    def of(self, i: int) -> np.ndarray:
        return self.configs[self.offsets[i] : self.offsets[i + 1]]

    def counts(self) -> np.ndarray:
        return np.diff(self.offsets)

    def pose_index(self) -> np.ndarray:
        """Pose index of every row."""
        return np.repeat(np.arange(len(self)), self.counts())

    def select(self, keep: np.ndarray) -> IKSolutions:
        """Keep rows where `keep` is true (e.g. collision-free ones)."""
        owner = self.pose_index()[keep]
        offsets = np.zeros(len(self) + 1, dtype=np.int64)
        np.cumsum(np.bincount(owner, minlength=len(self)), out=offsets[1:])
        return IKSolutions(self.configs[keep], offsets, self.group[keep])


class Robot:
    """An arm loaded from its URDF through pinocchio, with a movable base pose."""

    def __init__(self, urdf: Path, tool_frame: str, accel: np.ndarray, ik: IKSpec) -> None:
        self.urdf = Path(urdf)
        self.model = pin.buildModelFromUrdf(str(self.urdf))
        self.data = self.model.createData()
        self.dof = self.model.nq
        if not self.model.existFrame(tool_frame):
            raise ValueError(f"{self.urdf}: tool frame {tool_frame!r} not found")
        self.tool_frame = tool_frame
        self.tool_id = self.model.getFrameId(tool_frame)
        self.joint_names = list(self.model.names[1:])
        self.lower = np.array(self.model.lowerPositionLimit, dtype=float)
        self.upper = np.array(self.model.upperPositionLimit, dtype=float)
        self.vmax = np.array(self.model.velocityLimit, dtype=float)
        accel = np.broadcast_to(np.asarray(accel, dtype=float), (self.dof,)).copy()
        self.amax = accel
        self.T_world_base = np.eye(4)
        self.chain = KinematicChain.from_model(self.model, self.tool_id)
        if ik.solver == "ur_analytic":
            self._ik: _IKSolver = _URAnalyticIK(self, ik)
        else:
            self._ik = _NumericIK(self, ik)

    @classmethod
    def from_spec(cls, spec: EnvSpec) -> Robot:
        r = spec.robot
        robot = cls(r.urdf_path(), r.tool_frame, np.array(r.acceleration_limits), r.ik)
        if len(r.acceleration_limits) not in (1, robot.dof):
            raise ValueError(
                f"{spec.source}: robot.acceleration_limits: need 1 or {robot.dof} values, "
                f"got {len(r.acceleration_limits)}"
            )
        robot.set_base(base_transform(*spec.base.poses[0]))
        return robot

    def set_base(self, T_world_base: np.ndarray) -> None:
        self.T_world_base = np.asarray(T_world_base, dtype=float).copy()
        self._T_base_world = np.linalg.inv(self.T_world_base)

    def within_limits(self, Q: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        Q = np.atleast_2d(Q)
        return np.all((Q >= self.lower - tol) & (Q <= self.upper + tol), axis=-1)

    # --- forward kinematics -------------------------------------------------------------------
    def fk(self, q: np.ndarray) -> np.ndarray:
        """Tool-tip pose in the world (pinocchio)."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return self.T_world_base @ self.data.oMf[self.tool_id].homogeneous

    def fk_batch(self, Q: np.ndarray) -> np.ndarray:
        """Tool-tip poses in the world for configurations (B, dof), vectorised numpy chain."""
        return self.T_world_base @ self.chain.fk(np.atleast_2d(Q))

    def frame_pose(self, q: np.ndarray, frame: str) -> np.ndarray:
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return self.T_world_base @ self.data.oMf[self.model.getFrameId(frame)].homogeneous

    # --- inverse kinematics -------------------------------------------------------------------
    def ik(self, pose: np.ndarray) -> np.ndarray:
        """Every distinct configuration within limits reaching `pose` (world frame): (n, dof)."""
        return self.ik_batch(np.asarray(pose)[None]).configs

    def ik_batch(self, poses: np.ndarray, twins: bool = True) -> IKSolutions:
        """All IK solutions of poses (N,4,4) in the world frame. `twins=False` keeps one
        configuration per physical arm pose (enough to ask "is the pose reachable?")."""
        poses = np.asarray(poses, dtype=float).reshape(-1, 4, 4)
        return self._ik.solve(self._T_base_world @ poses, twins)


class KinematicChain:
    """The serial chain as arrays (`Robot.chain`): joint placements (n, 4, 4) in their parents,
    joint axes (n, 3) in their own frames, the tool frame (4, 4) in the last joint's; for batched
    FK here, and for the compiled kernels (numeric IK, the geometry model) that take arrays."""

    def __init__(self, placements: np.ndarray, axes: np.ndarray, tool: np.ndarray) -> None:
        self.placements = placements
        self.axes = axes
        self.tool = tool

    @classmethod
    def from_model(cls, model: pin.Model, tool_id: int) -> KinematicChain:
        placements = np.array(
            [model.jointPlacements[j].homogeneous for j in range(1, model.njoints)]
        )
        axes = []
        for j in range(1, model.njoints):
            sc = model.joints[j].shortname()
            if not sc.startswith("JointModelR"):
                raise ValueError(f"only revolute joints are supported, got {sc}")
            axes.append(
                {"X": [1, 0, 0], "Y": [0, 1, 0], "Z": [0, 0, 1]}[sc[-1]]
                if sc[-1] in "XYZ"
                else np.asarray(model.joints[j].extract().axis).ravel()
            )
        frame = model.frames[tool_id]
        if frame.parentJoint != model.njoints - 1:
            raise ValueError("the tool frame must hang off the last joint")
        return cls(placements, np.array(axes, dtype=float), frame.placement.homogeneous)

    def _rot(self, q: np.ndarray, j: int) -> np.ndarray:
        """Rotation matrices (B,3,3) about joint j's axis (Rodrigues)."""
        k = self.axes[j]
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        s, c = np.sin(q)[:, None, None], np.cos(q)[:, None, None]
        return np.eye(3) + s * K + (1 - c) * (K @ K)

    def fk(self, Q: np.ndarray) -> np.ndarray:
        B = Q.shape[0]
        R = np.broadcast_to(np.eye(3), (B, 3, 3))
        p = np.zeros((B, 3))
        for j in range(len(self.axes)):
            P = self.placements[j]
            p = p + R @ P[:3, 3]
            R = R @ P[:3, :3]
            R = R @ self._rot(Q[:, j], j)
        p = p + R @ self.tool[:3, 3]
        R = R @ self.tool[:3, :3]
        T = np.zeros((B, 4, 4))
        T[:, :3, :3] = R
        T[:, :3, 3] = p
        T[:, 3, 3] = 1.0
        return T


class _IKSolver:
    def solve(self, poses_base: np.ndarray, twins: bool = True) -> IKSolutions:
        raise NotImplementedError


class _URAnalyticIK(_IKSolver):
    """Analytic UR IK plus 2π twins. ur-analytic-ik works in the DH base frame (base_link rotated
    by π about z) and on the flange (tool0); both offsets are taken from the URDF.

    Full solution sets (`twins=True`) come from ur-analytic-ik, whose solution order the
    decomposition's tie-breaks (and its cached results) depend on. Reachability queries
    (`twins=False`: one configuration per physical arm pose, order irrelevant) use the compiled
    closed form of `hap_gym.ik_ur` on the DH lengths identified from this URDF, batched: the same
    solution sets (tested against ur-analytic-ik), without a Python call per pose."""

    def __init__(self, robot: Robot, spec: IKSpec) -> None:
        import ur_analytic_ik

        self._solver = getattr(ur_analytic_ik, spec.ur_model)
        model = robot.model
        if not model.existFrame("tool0"):
            raise ValueError(f"{robot.urdf}: UR analytic IK needs a 'tool0' frame")
        fid = model.getFrameId("tool0")
        data = model.createData()
        q0 = pin.neutral(model)
        pin.framesForwardKinematics(model, data, q0)
        T_base_flange = data.oMf[fid].homogeneous
        T_base_tip = data.oMf[robot.tool_id].homogeneous
        self._T_flange_tip_inv = np.linalg.inv(np.linalg.inv(T_base_flange) @ T_base_tip)
        self._T_dh_base = np.diag([-1.0, -1.0, 1.0, 1.0])
        from hap_gym.kinematics.ik_ur import dh_from_model

        def flange_dh(q: np.ndarray) -> np.ndarray:
            pin.framesForwardKinematics(model, data, q)
            return self._T_dh_base @ data.oMf[fid].homogeneous

        self._dh = dh_from_model(flange_dh)
        self.lower, self.upper = robot.lower, robot.upper
        # Joints whose range spans more than 2π get a twin q - 2π·sign(q).
        self._twinnable = (self.upper - self.lower) > TWO_PI + 1e-9
        n_twin = int(self._twinnable.sum())
        self._pattern = np.array(list(itertools.product([0.0, 1.0], repeat=n_twin)))

    def solve(self, poses_base: np.ndarray, twins: bool = True) -> IKSolutions:
        flange_dh = self._T_dh_base @ poses_base @ self._T_flange_tip_inv
        if not twins:
            return self._solve_compiled(flange_dh)
        raw, owner = [], []
        ik = self._solver.inverse_kinematics
        for i, T in enumerate(flange_dh):
            sols = ik(np.ascontiguousarray(T))
            raw.extend(sols)
            owner.extend([i] * len(sols))
        N = len(poses_base)
        dof = len(self.lower)
        if not raw:
            return IKSolutions(
                np.zeros((0, dof)), np.zeros(N + 1, dtype=np.int64), np.zeros(0, dtype=np.int64)
            )
        base = np.array(raw)
        owner = np.array(owner)
        finite = np.all(np.isfinite(base), axis=1)
        base, owner = base[finite], owner[finite]
        base = (base + np.pi) % TWO_PI - np.pi  # canonical in [-π, π)
        base, owner = _dedupe_exact(base, owner)
        # twins: every subset of twinnable joints shifted by -2π·sign(q)
        shift = np.zeros((len(self._pattern), dof))
        shift[:, self._twinnable] = self._pattern
        Q = np.empty((len(base) * len(shift), dof))
        ok = np.empty(len(Q), dtype=np.bool_)
        _twin_rows(base, shift, self.lower - 1e-12, self.upper + 1e-12, Q, ok)
        group = np.repeat(np.arange(len(base)), len(self._pattern))
        own = np.repeat(owner, len(self._pattern))
        if not ok.all():
            Q, own, group = Q[ok], own[ok], group[ok]
        # rows are already grouped by pose: `base` is in pose order and twins follow their row
        offsets = np.zeros(N + 1, dtype=np.int64)
        np.cumsum(np.bincount(own, minlength=N), out=offsets[1:])
        return IKSolutions(Q, offsets, group)

    def _solve_compiled(self, flange_dh: np.ndarray) -> IKSolutions:
        """One row per physical arm pose (joints in [-π, π), deduplicated as `_dedupe_exact`
        does), from `hap_gym.kinematics.ik_ur.ur_ik`."""
        from hap_gym.kinematics.ik_ur import ur_ik
        from hap_gym.util.threads import in_threads

        N, dof = len(flange_dh), len(self.lower)
        T = np.ascontiguousarray(flange_dh)
        out = np.empty((N, 8, dof))
        count = np.zeros(N, dtype=np.int64)

        def run(sl: slice) -> None:
            ur_ik(T[sl], self._dh, out[sl], count[sl])

        in_threads(N, run, parallel=True, rows=2048)
        base = out[np.arange(8)[None, :] < count[:, None]]
        offsets = np.zeros(N + 1, dtype=np.int64)
        np.cumsum(count, out=offsets[1:])
        return IKSolutions(base, offsets, np.arange(len(base), dtype=np.int64))


@njit(cache=True)
def _twin_rows(base, shift, lo, hi, Q, ok):
    """Q[i·P + k] = base[i] + shift[k] · (−2π·sign(base[i])) (sign 0 counts as +), ok = within
    [lo, hi]: the numpy expression it replaced, element by element."""
    P, dof = shift.shape
    for i in range(base.shape[0]):
        for k in range(P):
            r = i * P + k
            inside = True
            for j in range(dof):
                step = -TWO_PI * (1.0 if base[i, j] >= 0 else -1.0)
                v = base[i, j] + shift[k, j] * step
                Q[r, j] = v
                inside = inside and lo[j] <= v <= hi[j]
            ok[r] = inside
    return Q


def _dedupe_exact(
    Q: np.ndarray, owner: np.ndarray, decimals: int = 8
) -> tuple[np.ndarray, np.ndarray]:
    """Drop repeated rows of the same owner (equal after rounding), keeping first occurrences.

    `owner` must be sorted (rows grouped by owner); duplicates are looked for among the few rows
    of each owner only, vectorised over owners."""
    R = np.round(Q, decimals)
    n = len(Q)
    start = np.searchsorted(owner, owner, side="left")
    rank = np.arange(n) - start
    width = int(rank.max()) + 1 if n else 0
    dup = np.zeros(n, dtype=bool)
    for lag in range(1, width):  # compare each row with the row `lag` places before it
        i = np.flatnonzero(rank >= lag)
        dup[i] |= np.all(R[i] == R[i - lag], axis=1)
    return Q[~dup], owner[~dup]


def _dedupe_tol(Q: np.ndarray, owner: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Greedy dedupe per owner: drop a row within `tol` (L-inf) of an earlier kept row."""
    order = np.argsort(owner, kind="stable")
    Q, owner = Q[order], owner[order]
    bounds = np.flatnonzero(np.diff(owner)) + 1
    keep = np.zeros(len(Q), dtype=bool)
    for lo, hi in zip(np.r_[0, bounds], np.r_[bounds, len(Q)], strict=True):
        G = Q[lo:hi]
        close = np.max(np.abs(G[:, None] - G[None]), axis=2) <= tol
        kept = np.zeros(len(G), dtype=bool)
        for i in range(len(G)):
            if not np.any(close[i] & kept):
                kept[i] = True
        keep[lo:hi] = kept
    return Q[keep], owner[keep]


class _NumericIK(_IKSolver):
    """Batched damped-least-squares IK from a fixed set of seeds, for redundant arms.

    Every pose starts from the same restarts (so neighbouring poses converge to neighbouring
    solutions); the (pose, restart) problems run compiled and on threads
    (`hap_gym.kinematics.ik_numeric`); converged results stay inside the limits, are verified,
    and deduplicated at `dedupe_tol`.
    """

    def __init__(self, robot: Robot, spec: IKSpec) -> None:
        self.spec = spec
        self.chain = robot.chain
        self.lower, self.upper = robot.lower, robot.upper
        rng = np.random.default_rng(spec.seed)
        self.starts = rng.uniform(self.lower, self.upper, size=(spec.restarts, robot.dof))
        self.chunk = max(1, 20000 // spec.restarts)

    def solve(self, poses_base: np.ndarray, twins: bool = True) -> IKSolutions:
        parts_q, parts_own = [], []
        for start in range(0, len(poses_base), self.chunk):
            Q, own = self._solve_chunk(poses_base[start : start + self.chunk])
            parts_q.append(Q)
            parts_own.append(own + start)
        N, dof = len(poses_base), len(self.lower)
        Q = np.concatenate(parts_q) if parts_q else np.zeros((0, dof))
        own = np.concatenate(parts_own) if parts_own else np.zeros(0, dtype=np.int64)
        offsets = np.zeros(N + 1, dtype=np.int64)
        np.cumsum(np.bincount(own, minlength=N), out=offsets[1:])
        return IKSolutions(Q, offsets, np.arange(len(Q), dtype=np.int64))

    def _solve_chunk(self, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        from hap_gym.kinematics.ik_numeric import solve_dls_rows
        from hap_gym.util.threads import in_threads

        c, sp = self.chain, self.spec
        T = np.ascontiguousarray(targets)
        n = len(T) * len(self.starts)
        Q = np.empty((n, len(self.lower)))
        ok = np.zeros(n, dtype=np.bool_)

        def run(sl: slice) -> None:
            solve_dls_rows(
                c.placements, c.axes, c.tool, self.starts, T, self.lower, self.upper,
                sp.iterations, sp.tolerance_pos, sp.tolerance_rot, sl.start, sl.stop, Q, ok,
            )  # fmt: skip

        in_threads(n, run, parallel=True, rows=512)
        owner = np.repeat(np.arange(len(targets)), len(self.starts))
        return _dedupe_tol(Q[ok], owner[ok], sp.dedupe_tol)
