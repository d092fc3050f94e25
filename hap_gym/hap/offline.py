"""HAP's offline stage on a real world: task space T̂, graph G, the decomposition, and its cache.

This adapts the PyBullet world to the array core in `hap_gym.hap.decompose`: IK solution
sets (with 2π-twin groups), edge feasibility by IK at interpolated poses, and a batched C-space
segment checker. Results are cached as npz (no pickle) under `$HAP_GYM_CACHE` (default
`~/.cache/hap-gym`), keyed by the spec, robot file, poses, parameters and format version.

Validity models. The task nodes' IK solutions are the world's (`World.are_valid`: free in
PyBullet *and* in the compiled geometry): they become task goals. The checks that only shape
the graph and the roadmap, the interior poses of task edges (`feasible_edges`) and the C-space
segments between solutions (`OfflineProblem.segment_checkers`), use the compiled geometry model
alone (`World.geometry`, the model the motion planners already plan on):

* it holds the same primitives as the PyBullet scene and is the conservative one of the two
  (tests/test_geometry.py: on random configurations it never accepts one PyBullet rejects), so
  "free in both" equals "free in the compiled model" wherever that holds, and dropping PyBullet
  does not loosen the checks; PyBullet from Python costs tens of µs a configuration against a
  few µs compiled (threaded), and these checks are most of the offline stage's configurations
  (1.8k user poses: ~40k interior poses, ~40k segments);
* nothing here is executed unchecked: a roadmap path is only a seed for the motion pipeline,
  whose returned trajectory is validated densely (full mode: `World.are_valid`, PyBullet
  included).

tests/test_offline.py checks every roadmap edge of a decomposition densely in PyBullet.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from hap_gym.config.hap import HAPSpec, with_overrides
from hap_gym.config.spec import EnvSpec
from hap_gym.hap.decompose import IKSet, ProgressInfo, decompose, params_json, radius_edges
from hap_gym.hap.decomposition import FORMAT_VERSION, CacheError, Decomposition
from hap_gym.scene.reach import any_valid_ik, valid_ik
from hap_gym.scene.taskspace import grid_poses
from hap_gym.scene.world import COLLISION_MODEL_VERSION, World
from hap_gym.util.paths import cache_root
from hap_gym.util.status import status, subspace_status

EDGE_CHECK_STEP = 0.03  # m between the interior poses of an edge that must have a valid IK

#: bumped when the validity model of the offline stage's edge and segment checks changes
#: (2: compiled geometry alone, see the module docstring); part of the decomposition cache key
OFFLINE_CHECKS_VERSION = 2


def cache_dir() -> Path:
    return cache_root()


def load_hap_params(spec: EnvSpec, overrides: dict[str, Any] | None = None) -> HAPSpec:
    """The env's decomposition parameters (its spec's `hap:` section) with `overrides` (e.g.
    `--set key=value`) applied and validated by the same model, which the core takes as it is;
    a bad override raises a ValueError naming the spec file and the field."""
    return with_overrides(spec.source or spec.name, spec.hap, overrides or {})


def _slerp_points(
    Ta: np.ndarray, Tb: np.ndarray, s: np.ndarray, Ra=None, Rb=None, still=None
) -> np.ndarray:
    """Poses at fractions s along each edge: position lerp, orientation slerp. (E, S, 4, 4).
    `Ra`/`Rb`: the ends' orientations as scipy Rotations, if the caller has them already.
    `still` (E, 3, 3): for edges whose ends have equal rotation matrices, the slerp's result at
    every fraction, `(Ra * Rotation.from_rotvec(0)).as_matrix()`: their relative rotation is
    then exactly the identity (its vector part cancels term by term), so it is taken as given
    instead of slerped per fraction."""
    from scipy.spatial.transform import Rotation

    E, S = len(Ta), len(s)
    out = np.zeros((E, S, 4, 4))
    out[..., 3, 3] = 1.0
    out[..., :3, 3] = Ta[:, None, :3, 3] + s[None, :, None] * (
        Tb[:, None, :3, 3] - Ta[:, None, :3, 3]
    )
    turn = np.ones(E, dtype=bool)
    if still is not None:
        turn = ~np.all(Ta[:, :3, :3] == Tb[:, :3, :3], axis=(1, 2))
        out[~turn, :, :3, :3] = still[~turn][:, None]
    if not turn.any():
        return out
    Ra = Rotation.from_matrix(Ta[turn, :3, :3]) if Ra is None else Ra[np.flatnonzero(turn)]
    Rb = Rotation.from_matrix(Tb[turn, :3, :3]) if Rb is None else Rb[np.flatnonzero(turn)]
    rel = (Ra.inv() * Rb).as_rotvec()
    for j, sj in enumerate(s):
        out[turn, j, :3, :3] = (Ra * Rotation.from_rotvec(sj * rel)).as_matrix()
    return out


def feasible_edges(world: World, poses: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Keep edges whose interpolated interior poses all have an IK solution (at some base pose)
    that is within the limits and free in the compiled geometry model (see the module
    docstring)."""
    from scipy.spatial.transform import Rotation

    if len(edges) == 0:
        return edges
    length = np.linalg.norm(poses[edges[:, 0], :3, 3] - poses[edges[:, 1], :3, 3], axis=1)
    n_mid = np.maximum(1, np.ceil(length / EDGE_CHECK_STEP).astype(int) - 1)
    keep = np.ones(len(edges), dtype=bool)

    def valid(Q: np.ndarray) -> np.ndarray:
        return world.fast_checker.are_valid(Q, parallel=True)

    rot = Rotation.from_matrix(poses[:, :3, :3])  # once per pose, not per edge end
    still = (rot * Rotation.from_rotvec(np.zeros((len(poses), 3)))).as_matrix()
    for m in np.unique(n_mid):  # edges of equal interior point count in one batch
        sel = np.flatnonzero(n_mid == m)
        s = np.arange(1, m + 1) / (m + 1)
        ea, eb = edges[sel, 0], edges[sel, 1]
        mids = _slerp_points(poses[ea], poses[eb], s, rot[ea], rot[eb], still[ea])
        mids = mids.reshape(-1, 4, 4)
        ok = np.zeros(len(mids), dtype=bool)
        for b in range(len(world.spec.base.poses)):
            with world.at_base(b):
                todo = ~ok
                ok[todo] = any_valid_ik(world, mids[todo], valid)
        keep[sel] = ok.reshape(len(sel), m).all(axis=1)
    return edges[keep]


class OfflineProblem:
    """T̂ with its IK sets per base pose and the feasible graph, ready for `decompose`."""

    def __init__(self, world: World, poses: np.ndarray, params: HAPSpec) -> None:
        self.world, self.params = world, params
        spec = world.spec
        self.iksets: list[IKSet] = []
        counts = np.zeros(len(poses), dtype=np.int64)
        for b in range(len(spec.base.poses)):
            with world.at_base(b):
                sols = valid_ik(world, poses)
            self.iksets.append(IKSet(sols.configs, sols.offsets, sols.group))
            counts += sols.counts()
        self.valid = counts > 0
        # T̂ keeps poses with at least one valid IK solution (at some base pose)
        self.poses = poses
        self.positions = poses[:, :3, 3]
        cand = radius_edges(self.positions, params.edge_radius)
        cand = cand[self.valid[cand[:, 0]] & self.valid[cand[:, 1]]]
        self.edges = feasible_edges(world, poses, cand)

    def segment_checkers(self) -> list[Callable[[np.ndarray, np.ndarray], np.ndarray]]:
        """One batched C-space segment checker per base pose: the interior of each segment, at
        `cspace_resolution`, in the compiled geometry model (`GeometryModel.segments_free`; the
        ends are IK solutions the world accepted). See the module docstring for why the
        compiled model alone."""
        world = self.world
        res = self.params.cspace_resolution

        def for_base(b: int):
            def segments_free(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
                if world.base_index != b:
                    world.set_base(b)
                return world.fast_checker.segments_free(qa, qb, res, parallel=True)

            return segments_free

        return [for_base(b) for b in range(len(self.iksets))]


#: RRT-Connect samples spent proving a subspace reachable from home (see subspace_reachability)
REACHABILITY_SAMPLES = 3000


def subspace_reachability(
    world: World, dec: Decomposition, samples: int = REACHABILITY_SAMPLES
) -> np.ndarray:
    """(K,) bool: can the arm get from home to the subspace's entry node in the static scene?
    A compiled RRT-Connect (seeded, `samples` samples) at the subspace's base. A subspace can
    lie in a pocket of C-space that no motion from home reaches (seen on the UR5: a wrist-flipped
    branch deep in a cell); HAP would assign tasks to it and every one of them would fail."""
    from hap_gym.motion.rrt import plan_rrt_connect

    out = np.zeros(dec.n_subspaces, dtype=bool)
    for k in range(dec.n_subspaces):
        with world.at_base(int(dec.base_index[k])):
            q = dec.configs[k, dec.entry_node(k)]
            r = plan_rrt_connect(
                world.fast_checker, dec.home, q, np.random.default_rng(k), max_samples=samples
            )
        out[k] = r.success
    return out


#: spec fields left out of the spec's digest in the cache key: those the offline stage never reads
#: (online sampling, motion, the gym id; changing them keeps cached decompositions), and `hap`,
#: whose values the key hashes as the parameters actually used (overrides applied)
NOT_IN_DECOMPOSITION = ("gym_id", "tasks", "objects", "motion", "hap")


def decomposition_key(spec: EnvSpec, poses: np.ndarray, params: HAPSpec, empty: bool) -> str:
    h = hashlib.sha256()
    parts = (
        spec.digest(exclude=NOT_IN_DECOMPOSITION),
        params_json(params),
        f"v{FORMAT_VERSION}",
        f"collision={COLLISION_MODEL_VERSION}",
        f"checks={OFFLINE_CHECKS_VERSION}",
        f"reach={REACHABILITY_SAMPLES}",
        f"empty={empty}",
    )
    for part in parts:
        h.update(part.encode())
    h.update(np.ascontiguousarray(poses).tobytes())
    return h.hexdigest()[:24]


def run_decomposition(
    spec: EnvSpec,
    *,
    params: HAPSpec | None = None,
    poses: np.ndarray | None = None,
    empty_scene: bool = False,
    use_cache: bool = True,
    progress: Callable[[ProgressInfo], None] | None = None,
) -> tuple[Decomposition, dict[str, Any]]:
    """Decompose (or load from cache) the task space of `spec`. Returns the result and run info
    (`cache`: hit|miss, `seconds`, `n_poses`, `n_valid`, `n_edges`)."""
    params = params or load_hap_params(spec)
    poses = grid_poses(spec) if poses is None else poses
    key = decomposition_key(spec, poses, params, empty_scene)
    path = cache_dir() / f"{spec.name}-{key}.npz"
    if use_cache and path.exists():
        t0 = time.perf_counter()
        try:
            dec = Decomposition.load_npz(path, expected_key=key)
            info = dict(dec.stats.get("run_info", {}))
            info.update(cache="hit", seconds=time.perf_counter() - t0, cache_file=str(path))
            return dec, info
        except CacheError as e:
            warnings.warn(f"{path}: unusable cache ({e}); recomputing", stacklevel=2)
    kept = f"cached in {path.parent}" if use_cache else "not cached"
    status(f"{spec.name}: computing the HAP decomposition of {len(poses)} poses ({kept})")
    progress = progress or subspace_status(spec.name, params.max_subspaces)
    t0 = time.perf_counter()
    with World(spec, with_shelf=not empty_scene, warm_planner_kernels=False) as world:
        prob = OfflineProblem(world, poses, params)
        t_prep = time.perf_counter() - t0
        dec = decompose(
            prob.positions,
            prob.iksets if spec.mobile else prob.iksets[0],
            prob.edges,
            prob.segment_checkers() if spec.mobile else prob.segment_checkers()[0],
            params,
            progress,
            poses=poses,
            home_ik_solutions=world.home_solutions,
            key=key,
        )
        t_reach = time.perf_counter()
        reachable = subspace_reachability(world, dec)
        t_reach = time.perf_counter() - t_reach
    seconds = time.perf_counter() - t0
    info = {
        "n_poses": int(len(poses)),
        "n_valid": int(prob.valid.sum()),
        "n_edges": int(len(prob.edges)),
        "prep_seconds": t_prep,
        "reachability_seconds": t_reach,
        "seconds": seconds,
    }
    status(f"{spec.name}: decomposition done in {seconds:.1f} s: {dec.n_subspaces} subspace(s)")
    dec = dataclasses.replace(
        dec,
        subspace_reachable=reachable,
        stats_json=json.dumps({**dec.stats, "run_info": info}, sort_keys=True),
    )
    if use_cache:
        path.parent.mkdir(parents=True, exist_ok=True)
        dec.save_npz(path)
    info.update(cache="miss", cache_file=str(path) if use_cache else None)
    return dec, info
