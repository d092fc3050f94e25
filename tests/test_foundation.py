"""Robots, IK, world and specs: the foundation the planners stand on."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet as p
import pytest
import ur_analytic_ik
import yaml

from hap_gym.config.spec import SpecError, load_env_spec
from hap_gym.kinematics.robot import rotation_angle
from hap_gym.scene.layout import shelf_boxes
from hap_gym.scene.reach import any_valid_ik, valid_ik
from hap_gym.scene.taskspace import grid_poses
from hap_gym.scene.world import World
from hap_gym.util.paths import assets_dir, envs_dir


def _random_q(robot, n, seed=0):
    return np.random.default_rng(seed).uniform(robot.lower, robot.upper, size=(n, robot.dof))


@pytest.mark.parametrize("world_name", ["ur5_world", "sawyer_world"])
def test_fk_pinocchio_matches_pybullet_and_batch(world_name, request):
    world = request.getfixturevalue(world_name)
    robot = world.robot
    Q = _random_q(robot, 50)
    T_batch = robot.fk_batch(Q)
    for q, Tb in zip(Q, T_batch, strict=True):
        T_pin = robot.fk(q)
        T_pb = world.tool_pose_bullet(q)
        assert np.abs(T_pin - Tb).max() < 1e-12
        assert np.linalg.norm(T_pin[:3, 3] - T_pb[:3, 3]) < 1e-5
        assert rotation_angle(T_pin[:3, :3], T_pb[:3, :3]) < 1e-5


def test_ur5_frames_match_ur_analytic_ik(ur5_world):
    """The URDF's base_link→tool0 equals Rz(π) · (ur-analytic-ik's DH FK)."""
    robot = ur5_world.robot
    Rz = np.diag([-1.0, -1.0, 1.0, 1.0])
    for q in _random_q(robot, 100):
        T_dh = ur_analytic_ik.ur5.forward_kinematics(*q)
        T_urdf = np.linalg.inv(robot.T_world_base) @ robot.frame_pose(q, "tool0")
        assert np.abs(Rz @ T_dh - T_urdf).max() < 1e-9


def test_ur5_ik_roundtrip_and_twins(ur5_world):
    robot = ur5_world.robot
    Q = _random_q(robot, 600, seed=1)
    poses = robot.fk_batch(Q)
    sols = robot.ik_batch(poses)
    assert (sols.counts() > 0).all()
    T = robot.fk_batch(sols.configs)
    idx = sols.pose_index()
    assert np.abs(T - poses[idx]).max() < 1e-6
    assert robot.within_limits(sols.configs).all()
    for i in range(0, 600, 50):
        S = sols.of(i)
        assert np.min(np.max(np.abs(S - Q[i]), axis=1)) < 1e-6, "the generating q is found"
        assert len(np.unique(np.round(S, 9), axis=0)) == len(S), "solutions are distinct"
    # twins: a canonical solution in (-π, π) has 2^5 twins (elbow limited to ±π)
    groups, counts = np.unique(sols.group, return_counts=True)
    assert counts.max() == 32
    S = sols.configs[sols.group == groups[np.argmax(counts)]]
    d = S - S[0]
    assert np.allclose(np.round(d / (2 * np.pi)) * 2 * np.pi, d, atol=1e-9)
    assert np.all(d[:, 2] == 0.0)


def test_compiled_ur_ik_matches_ur_analytic_ik(ur5_world):
    """Reachability queries (`twins=False`) use the compiled closed form of
    hap_gym.kinematics.ik_ur: the same solution set as ur-analytic-ik (one row per physical arm
    pose, joints in [-π, π))."""
    robot = ur5_world.robot
    Q = _random_q(robot, 400, seed=11)
    poses = robot.fk_batch(Q)
    poses = np.concatenate([poses, poses[:50] + np.diag([0, 0, 0, 0])])  # repeats stay repeats
    poses[-10:, :3, 3] += [3.0, 0.0, 0.0]  # out of reach: no solution
    fast = robot.ik_batch(poses, twins=False)
    # ur-analytic-ik's target: the flange (tool0) in the DH base frame (base_link turned by π)
    q0 = np.zeros(robot.dof)
    T_flange_tip = np.linalg.inv(robot.frame_pose(q0, "tool0")) @ robot.fk(q0)
    Rz = np.diag([-1.0, -1.0, 1.0, 1.0])
    flange = Rz @ np.linalg.inv(robot.T_world_base) @ poses @ np.linalg.inv(T_flange_tip)
    for i in range(len(poses)):
        ref = np.array(ur_analytic_ik.ur5.inverse_kinematics(np.ascontiguousarray(flange[i])))
        ref = (ref.reshape(-1, 6) + np.pi) % (2 * np.pi) - np.pi
        ref = np.unique(np.round(ref, 8), axis=0)
        got = fast.of(i)
        assert len(got) == len(ref), i
        if len(ref):
            gap = np.abs((got[:, None] - ref[None] + np.pi) % (2 * np.pi) - np.pi).max(axis=2)
            assert gap.min(axis=1).max() < 1e-7 and gap.min(axis=0).max() < 1e-7
    assert np.all(fast.counts()[-10:] == 0)
    assert np.all(fast.configs >= -np.pi) and np.all(fast.configs < np.pi)
    T = robot.fk_batch(fast.configs)
    assert np.abs(T - poses[fast.pose_index()]).max() < 1e-6


def test_sawyer_ik_roundtrip_many_distinct(sawyer_world):
    robot = sawyer_world.robot
    Q = _random_q(robot, 500, seed=2)
    poses = robot.fk_batch(Q)
    sols = robot.ik_batch(poses)
    counts = sols.counts()
    assert (counts > 0).mean() > 0.98
    assert counts.mean() >= 20
    T = robot.fk_batch(sols.configs)
    idx = sols.pose_index()
    assert np.linalg.norm(T[:, :3, 3] - poses[idx, :3, 3], axis=1).max() <= 1e-5
    assert rotation_angle(T[:, :3, :3], poses[idx, :3, :3]).max() <= 1e-4
    assert robot.within_limits(sols.configs).all()
    S = sols.of(int(np.argmax(counts)))
    gaps = np.max(np.abs(S[:, None] - S[None]), axis=2) + np.eye(len(S)) * 10
    assert gaps.min() > 0.05 - 1e-12, "deduplicated at the configured tolerance"


def test_shelf_board_collides_and_home_does_not(ur5_world):
    world = ur5_world
    assert world.is_valid(world.home_solutions[0])
    board = shelf_boxes(world.spec.shelf)[1]  # the first board above the bottom
    T = grid_poses(world.spec)[0].copy()
    T[:3, 3] = (world.spec.shelf.front_x + 0.05, 0.15, board.center[2])
    sols = world.robot.ik(T)
    assert len(sols) > 0
    assert not world.are_valid(sols).any()


def test_self_collision_detected(ur5_world):
    world = ur5_world
    q = np.array([0.0, -1.57, 3.1, 0.0, 0.0, 0.0])  # forearm folded back onto the upper arm
    assert not world.is_valid(q)
    world.set_q(q)
    world.client.performCollisionDetection()
    contacts = [c for c in world.client.getContactPoints(world.body, world.body) if c[8] < 0]
    assert contacts, "the collision is between two links of the robot"


def test_segment_check_and_joint_limits(ur5_world):
    world = ur5_world
    home = world.home_solutions[0]
    assert world.segment_valid(home, home + 0.01)
    bad = home.copy()
    bad[2] = 4.0  # elbow beyond ±π
    assert not world.is_valid(bad)
    folded = np.array([0.0, -1.57, 3.1, 0.0, 0.0, 0.0])
    assert not world.segment_valid(home, folded, 0.05)


def test_any_valid_ik_equals_the_per_solution_loop(ur5_world, sawyer_world):
    """The batched, branch-ranked `any_valid_ik` answers as the loop it replaced: one
    `is_valid` per solution, in the solver's order, until one is valid."""
    for world in (ur5_world, sawyer_world):
        rng = np.random.default_rng(12)
        P = grid_poses(world.spec)
        P = P[rng.choice(len(P), 300, replace=False)]
        P[::3, :3, 3] += rng.normal(0, 0.08, size=(len(P[::3]), 3))
        sols = world.robot.ik_batch(P, twins=False)
        ref = np.zeros(len(P), dtype=bool)
        for i in range(len(P)):
            ref[i] = any(world.is_valid(q) for q in sols.of(i))
        assert 0.2 < ref.mean() < 1.0
        np.testing.assert_array_equal(any_valid_ik(world, P), ref)
        geo = world.geometry
        ref_geo = np.array([geo.are_valid(sols.of(i)).any() for i in range(len(P))])
        np.testing.assert_array_equal(any_valid_ik(world, P, geo.are_valid), ref_geo)


def test_grid_reachability_targets(ur5_world, sawyer_world):
    for world, target in ((ur5_world, 0.70), (sawyer_world, 0.90)):
        poses = grid_poses(world.spec)[::4]
        reach = (valid_ik(world, poses).counts() > 0).mean()
        assert reach >= target


def test_distance_terms_gradient_matches_finite_difference(ur5_world):
    world = ur5_world
    rng = np.random.default_rng(3)
    checked = 0
    for q in world.robot.ik(grid_poses(world.spec)[5])[:40]:
        idx, d, g = world.distance_terms(q[None], margin=0.05)
        if len(d) == 0:
            continue
        k = int(np.argmin(d))
        dq = rng.normal(size=world.dof) * 1e-4
        _, d2, _ = world.distance_terms((q + dq)[None], margin=0.2)
        # the same pair is the closest one for a tiny step
        assert abs(d2.min() - (d[k] + g[k] @ dq)) < 5e-4
        checked += 1
        if checked >= 5:
            break
    assert checked > 0


def test_worlds_do_not_leak_clients():
    spec = load_env_spec("bookshelf-ur5")
    ids = []
    for _ in range(50):
        w = World(spec)
        ids.append(w.client.id)
        w.close()
    assert not any(p.isConnected(physicsClientId=i) for i in set(ids))
    assert max(ids) < 10, "client ids are reused, not accumulated"


def _write_spec(tmp_path: Path, mutate) -> Path:
    raw = yaml.safe_load((envs_dir() / "bookshelf-ur5.yaml").read_text())
    raw["robot"]["urdf"] = str(assets_dir() / "ur5" / "ur5.urdf")
    mutate(raw)
    out = tmp_path / "bad.yaml"
    out.write_text(yaml.safe_dump(raw))
    return out


@pytest.mark.parametrize(
    ("mutate", "expected"),
    [
        (lambda r: r["shelf"].__setitem__("colour", "red"), "shelf.colour"),
        (lambda r: r["shelf"].__setitem__("rows", "three"), "shelf.rows"),
        (lambda r: r["shelf"].__setitem__("width", -0.5), "shelf.width"),
        (lambda r: r["robot"].__setitem__("urdf", "/nonexistent/robot.urdf"), "robot.urdf"),
        (
            lambda r: r["robot"].__setitem__("acceleration_limits", [0.0]),
            "robot.acceleration_limits",
        ),
        (lambda r: r.pop("shelf"), "shelf"),
    ],
)
def test_bad_spec_errors_name_file_and_field(tmp_path, mutate, expected):
    path = _write_spec(tmp_path, mutate)
    with pytest.raises(SpecError) as e:
        load_env_spec(path)
    msg = str(e.value)
    assert str(path) in msg and expected in msg


def test_unreachable_home_is_a_spec_error(tmp_path):
    path = _write_spec(tmp_path, lambda r: r["home"].__setitem__("position", [3.0, 0.0, 0.5]))
    spec = load_env_spec(path)
    with pytest.raises(SpecError) as e:
        World(spec)
    assert str(path) in str(e.value) and "home" in str(e.value)


def test_unknown_env_name():
    with pytest.raises(SpecError, match="unknown environment"):
        load_env_spec("no-such-env")


def test_distance_terms_match_brute_force_queries(ur5_world):
    """The PyBullet reference's AABB prefilters drop only pairs farther than the margin: same
    rows as asking PyBullet about every checked pair and every obstacle."""
    from hap_gym.scene.taskspace import sample_objects

    world = ur5_world
    cid = world.client.id
    rng = np.random.default_rng(9)
    try:
        for _ in range(3):
            world.set_objects(sample_objects(world.spec, rng))
            Q = rng.uniform(world.lower, world.upper, size=(60, world.dof))
            idx, d, _ = world.distance_terms_bullet(Q, 0.05)
            for k, q in enumerate(Q):
                world.set_q(q)
                ref = [
                    cp[8]
                    for a, b in world.self_collision.checked
                    for cp in p.getClosestPoints(
                        world.body,
                        world.body,
                        0.05,
                        linkIndexA=a,
                        linkIndexB=b,
                        physicsClientId=cid,
                    )
                ]
                ref += [
                    cp[8]
                    for body in world.obstacle_bodies
                    for cp in p.getClosestPoints(world.body, body, 0.05, physicsClientId=cid)
                    if cp[3] != -1
                ]
                assert np.allclose(sorted(ref), sorted(d[idx == k]), atol=1e-12)
    finally:
        world.set_objects([])


def test_layout_and_task_sampling_need_no_simulator():
    """The scene's layout, the task samplers and the decomposition plots import no PyBullet
    (`hap_gym.scene.layout` holds the simulator-free geometry)."""
    import subprocess
    import sys

    code = (
        "import sys, hap_gym.scene.layout, hap_gym.scene.taskspace, hap_gym.viz.plot; "
        "assert 'pybullet' not in sys.modules, 'pybullet imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_at_base_restores_the_base_it_found():
    """`World.at_base` moves to a base pose for a block and back to the one it found, also when
    the block raises (the mobile env: three base poses)."""
    with World(load_env_spec("bookshelf-ur5-mobile")) as world:
        home = world.base_index
        other = (home + 1) % len(world.spec.base.poses)
        T_home = world.robot.T_world_base.copy()
        world.set_base(other)
        with world.at_base(home):
            assert world.base_index == home
            np.testing.assert_array_equal(world.robot.T_world_base, T_home)
        assert world.base_index == other
        with pytest.raises(RuntimeError), world.at_base(home):
            raise RuntimeError
        assert world.base_index == other
        # the compiled model moved with it: the pedestal under the base found
        ped = world.geometry.obstacles[-1]
        x, y, _, _ = world.spec.base.poses[other]
        np.testing.assert_allclose(ped.pose[:2, 3], [x, y])
