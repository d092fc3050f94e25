"""Benchmarks printed as JSON by `hap-gym bench ...` (figures are measured, never assumed)."""

from __future__ import annotations

import time

import numpy as np

from hap_gym.robot import rotation_angle
from hap_gym.spec import load_env_spec
from hap_gym.taskspace import grid_poses
from hap_gym.world import World, valid_ik


def bench_kinematics(env: str, checks: int = 20000, seed: int = 0) -> dict:
    """All-solution IK over the grid, FK cross-checks and collision-check rate."""
    spec = load_env_spec(env)
    with World(spec) as world:
        robot = world.robot
        poses = grid_poses(spec)
        t0 = time.perf_counter()
        sols = robot.ik_batch(poses)
        ik_s = time.perf_counter() - t0
        idx = sols.pose_index()
        T = robot.fk_batch(sols.configs)
        pos_err = np.linalg.norm(T[:, :3, 3] - poses[idx, :3, 3], axis=1)
        rot_err = rotation_angle(T[:, :3, :3], poses[idx, :3, :3])
        rng = np.random.default_rng(seed)
        Qr = rng.uniform(robot.lower, robot.upper, size=(200, robot.dof))
        fk_err = max(
            float(np.linalg.norm(world.tool_pose_bullet(q)[:3, 3] - robot.fk(q)[:3, 3])) for q in Qr
        )
        Qc = rng.uniform(robot.lower, robot.upper, size=(checks, robot.dof))
        t0 = time.perf_counter()
        world.are_valid(Qc)
        cc_s = time.perf_counter() - t0
        reach = valid_ik(world, poses).counts() > 0
        counts = sols.counts()
        return {
            "env": spec.name,
            "robot": robot.urdf.stem,
            "dof": robot.dof,
            "grid_poses": len(poses),
            "ik_poses_per_s": len(poses) / ik_s,
            "ik_solutions_mean": float(counts.mean()),
            "ik_solutions_min": int(counts.min()),
            "ik_roundtrip_max_pos_err_m": float(pos_err.max(initial=0.0)),
            "ik_roundtrip_max_rot_err_rad": float(rot_err.max(initial=0.0)),
            "fk_pinocchio_vs_pybullet_max_err_m": fk_err,
            "collision_checks_per_s": checks / cc_s,
            "grid_reachable_fraction": float(reach.mean()),
        }
