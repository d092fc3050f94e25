"""Motion pipeline on a toy collision model (analytic distances): optimiser, fallback, retiming."""

from __future__ import annotations

import time

import numpy as np
import pytest
from pydantic import ValidationError
from toy_collision import PointRobot, disc_world, wall_world

from hap_gym.config.motion import MotionSpec, TrajOptSpec, with_motion_settings
from hap_gym.motion import (
    check_path,
    dense_checkpoints,
    densify,
    max_jerk,
    optimize,
    plan_bitstar,
    plan_segment,
    resample_path,
    retime_simple,
    retime_toppra,
)
from hap_gym.motion.measure import paper_measure
from hap_gym.motion.rrt import repair
from hap_gym.motion.timing import finite_difference_limits
from hap_gym.motion.topp import retime_topp

A = np.array([-0.8, 0.0])
B = np.array([0.8, 0.0])
FINE = 0.004  # independent check, 5x finer than the pipeline's resolution


def assert_valid_fast_segment(model: PointRobot, res, q_start, q_goal) -> None:
    """Fast mode's guarantee: the path it decided the move on (`waypoints`) is free at the
    pipeline's resolution; the executed samples follow the timed curve (checked or not:
    `validated`), from start to goal."""
    assert res.success and res.failure_reason is None
    assert check_path(model, res.waypoints, 0.02)
    np.testing.assert_allclose(res.Q[[0, -1]], [q_start, q_goal], atol=1e-9)
    assert res.exec_time_s == pytest.approx(res.times[-1])
    if res.validated:
        assert check_path(model, res.Q, 0.02)


def assert_valid_trajectory(model: PointRobot, res, q_start, q_goal) -> None:
    assert res.success and res.validated
    assert res.failure_reason is None
    assert len(res.times) == len(res.Q) >= 2
    np.testing.assert_allclose(res.Q[0], q_start, atol=1e-9)
    np.testing.assert_allclose(res.Q[-1], q_goal, atol=1e-9)
    assert model.are_valid(densify(res.Q, FINE)).all()
    assert res.exec_time_s == pytest.approx(res.times[-1])
    assert np.isfinite(res.max_jerk) and res.max_jerk >= 0


@pytest.mark.parametrize(
    ("mode", "shortcut", "source"),
    [("full", True, "straight"), ("full", False, "optimizer"), ("fast", True, "straight")],
)
def test_free_straight_segment_is_valid_and_short(mode: str, shortcut: bool, source: str) -> None:
    model = PointRobot(dof=3)
    q0, q1 = np.array([-0.5, 0.2, 0.1]), np.array([0.6, -0.3, 0.4])
    res = plan_segment(model, q0, q1, spec=MotionSpec(straight_shortcut=shortcut), mode=mode)
    assert_valid_trajectory(model, res, q0, q1)
    assert not res.fallback_used
    assert res.source == source
    assert res.path_length == pytest.approx(np.linalg.norm(q1 - q0), rel=1e-3)
    if mode == "full":
        assert res.optimizer_success and res.optimizer_iterations <= 3


def test_offset_disc_is_repaired_by_the_optimiser() -> None:
    model = disc_world()
    assert not check_path(model, np.array([A, B]), 0.02)
    res = plan_segment(model, A, B)
    assert_valid_trajectory(model, res, A, B)
    assert res.source == "optimizer" and not res.fallback_used
    assert res.path_length < 1.2 * np.linalg.norm(B - A)


@pytest.mark.parametrize("mode", ["full", "fast"])
def test_thin_board_is_not_tunnelled_and_is_repaired(mode: str) -> None:
    model = wall_world()
    assert not check_path(model, np.array([A, B]), 0.02)
    res = plan_segment(model, A, B, mode=mode, rng_seed=3)
    if mode == "full":
        assert_valid_trajectory(model, res, A, B)
    else:  # fast mode's taut path may graze the board's corner between its 0.02 checks
        assert_valid_fast_segment(model, res, A, B)
        assert res.Q[np.abs(res.Q[:, 0]) < 0.02, 1].max() < -0.35  # round its end, not through
    assert res.fallback_used and res.fallback_time_s > 0
    assert res.source in ("fallback+optimizer", "fallback")
    assert res.path_length > np.linalg.norm(B - A)


def test_optimiser_never_reports_a_tunnelling_success() -> None:
    """The board is thinner than the waypoint spacing. Without the dense check the optimiser
    reports success on a path through it (every waypoint free, the 5x finer check not); with
    `validation_resolution` it sees the crossing and fails as "tunnelling" on that same kind of
    path. The outcomes were measured (2026-12-21, on this code and on the lead's optimiser
    settings of that day): the optimiser draws nothing at random, so they are fixed."""
    model = wall_world()
    r = optimize(model, A, B, settings=TrajOptSpec(validation_resolution=None))
    assert r.waypoints.shape == (20, 2)
    assert r.success and model.are_valid(r.waypoints).all()
    assert not model.are_valid(densify(r.waypoints, FINE)).all(), "the scenario tunnels"
    r = optimize(model, A, B, settings=TrajOptSpec(validation_resolution=0.02))
    assert not r.success and r.status == "tunnelling"
    assert not model.are_valid(densify(r.waypoints, FINE)).all()  # it refused a crossing path


@pytest.mark.parametrize("which", ["goal", "start"])
def test_endpoint_in_collision_fails_cleanly_and_fast(which: str) -> None:
    model = wall_world()
    inside = np.array([0.0, 0.2])
    q0, q1 = (A, inside) if which == "goal" else (inside, B)
    s = MotionSpec(fallback_time_limit=0.5)
    res = plan_segment(model, q0, q1, spec=s)
    assert not res.success and not res.validated
    assert res.failure_reason == f"{which}_invalid"
    assert res.times.shape == (0,) and res.Q.shape == (0, 2)
    assert not res.fallback_used
    assert res.planning_time_s < s.fallback_time_limit


def test_unreachable_goal_fails_within_the_time_limit() -> None:
    # the goal sits inside a closed ring of overlapping discs: valid but unreachable
    angles = np.arange(0.0, 2 * np.pi, 0.3)
    ring = [(np.array([0.5 + 0.25 * np.cos(a), 0.25 * np.sin(a)]), 0.08) for a in angles]
    model = PointRobot(dof=2, spheres=ring)
    goal = np.array([0.5, 0.0])
    s = MotionSpec(fallback_time_limit=0.3)
    res = plan_segment(model, A, goal, spec=s)
    assert not res.success and res.fallback_used
    assert res.failure_reason == "optimizer_and_fallback_failed"
    assert res.fallback_time_s < s.fallback_time_limit + 0.2
    assert res.Q.shape == (0, 2)


def _curved_path() -> np.ndarray:
    t = np.linspace(0, 1, 25)
    return np.c_[np.cos(3 * t), np.sin(2 * t), 0.3 * t**2]


@pytest.mark.parametrize("retimer", ["toppra", "topp", "simple"])
def test_retimed_trajectory_respects_velocity_and_acceleration_limits(retimer: str) -> None:
    path = _curved_path()
    vmax, amax = np.array([1.0, 0.8, 0.5]), np.array([3.0, 2.0, 1.0])
    fn = {"toppra": retime_toppra, "topp": retime_topp, "simple": retime_simple}[retimer]
    out = fn(path, vmax, amax, 250.0)
    assert out is not None
    times, Q = out
    np.testing.assert_allclose(np.diff(times), 1 / 250.0, rtol=1e-9)
    np.testing.assert_allclose(Q[0], path[0], atol=1e-9)
    np.testing.assert_allclose(Q[-1], path[-1], atol=1e-9)
    v, a = finite_difference_limits(times, Q)
    assert np.all(v <= vmax * 1.02), v / vmax
    assert np.all(a <= amax * 1.05), a / amax
    assert max(np.max(v / vmax), np.max(a / amax)) > 0.9  # and it does use the limits


def test_compiled_topp_ra_is_toppras_law() -> None:
    """`retime_topp` (both modes' retimer) gives toppra's trajectory: the same number of samples
    and the same configurations, on random paths of 2-16 waypoints of the UR5's limits."""
    rng = np.random.default_rng(0)
    vmax, amax = np.full(6, 3.15), np.full(6, 10.0)
    for _ in range(25):
        n = int(rng.integers(2, 17))
        path = np.cumsum(rng.normal(size=(n, 6)) * rng.uniform(0.01, 0.6), axis=0)
        mine, ref = retime_topp(path, vmax, amax), retime_toppra(path, vmax, amax)
        assert len(mine[0]) == len(ref[0])
        np.testing.assert_allclose(mine[0], ref[0], atol=1e-12)
        np.testing.assert_allclose(mine[1], ref[1], atol=1e-5)


def test_kinked_seed_in_free_space_converges_to_the_evenly_spaced_straight_line() -> None:
    """In free space the optimiser's cost (squared joint steps) has the evenly spaced straight
    line as its unique minimum: run to convergence, the optimiser reaches it from a kinked seed
    (within 1e-4 rad of every waypoint); the pipeline checks the straight line once and keeps it
    instead."""
    model = PointRobot(dof=3)
    q0, q1 = np.array([-0.5, 0.2, 0.1]), np.array([0.6, -0.3, 0.4])
    kinked = np.array([[-0.2, 0.6, -0.3], [0.1, -0.6, 0.7], [0.4, 0.3, -0.2]])
    spec = MotionSpec()
    r = optimize(model, q0, q1, seed=kinked, settings=spec)
    assert r.success and r.status == "converged"
    line = np.linspace(q0, q1, spec.n_waypoints)
    assert np.abs(r.waypoints - line).max() < 1e-4, np.abs(r.waypoints - line).max()
    res = plan_segment(model, q0, q1, seed_path=kinked, spec=spec)
    assert res.source == "straight" and len(res.waypoints) == 2


def _box_world() -> PointRobot:
    """2-dof world with a box across the straight line (-0.8, 0) → (0.8, 0)."""
    return PointRobot(dof=2, boxes=[(np.array([0.0, 0.0]), np.array([0.15, 0.3]))], radius=0.02)


@pytest.mark.parametrize("mode", ["full", "fast"])
@pytest.mark.parametrize("side", [1.0, -1.0])
def test_a_seed_around_a_box_keeps_its_side(mode: str, side: float) -> None:
    """The straight line is blocked; a seed that passes above (below) the box stays above
    (below) it after the shortcut and the optimiser, and the trajectory is collision-free (in
    fast mode: the path it checked; its timed curve may graze the box's corners)."""
    model = _box_world()
    seed = np.array([A, [-0.4, 0.6 * side], [0.0, 0.7 * side], [0.4, 0.6 * side], B])
    res = plan_segment(model, A, B, seed_path=seed, mode=mode)
    if mode == "full":
        assert_valid_trajectory(model, res, A, B)
    else:
        assert_valid_fast_segment(model, res, A, B)
    assert res.source in ("optimizer", "seed"), res.source
    for P in (res.waypoints, res.Q):
        dense = densify(P, FINE)
        over = dense[np.abs(dense[:, 0]) < 0.15]  # level with the box
        assert len(over) and np.all(over[:, 1] * side > 0.25), over[:, 1].min()
    assert res.path_length < 0.9 * paper_path_length(seed), "shortened"


def test_a_seeded_segment_ends_at_a_local_optimum_of_the_optimisers_cost() -> None:
    """Around a box the optimiser's result is a local optimum within TrajOpt's convergence test
    (the local model predicts less than max(1e-4, 1e-3 × merit) of improvement): optimising again
    from it changes the cost by no more than that and moves no waypoint by more than 1e-3 rad."""
    from hap_gym.motion.trajopt import _smooth

    model = _box_world()
    spec = MotionSpec()
    seed = np.array([[-0.4, 0.6], [0.0, 0.7], [0.4, 0.6]])
    first = optimize(model, A, B, seed=seed, settings=spec)
    assert first.success and first.status == "converged"
    again = optimize(model, A, B, seed=first.waypoints[1:-1], settings=spec)
    assert again.success
    cost, cost2 = _smooth(first.waypoints, spec), _smooth(again.waypoints, spec)
    assert cost - cost2 <= max(spec.min_approx_improve, spec.min_approx_improve_frac * cost) + 1e-9
    assert np.abs(again.waypoints - first.waypoints).max() < 1e-3
    assert np.all(first.waypoints[:, 1] >= -1e-9)  # and it kept the seed's side


def paper_path_length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


@pytest.mark.parametrize("mode", ["full", "fast"])
def test_a_short_moves_jerk_is_bounded_by_the_straight_move_it_replaces(mode: str) -> None:
    """A short seeded move in free space (0.06 rad; at the velocity limit it takes 0.06 s, where
    a kink of the seed reads thousands of rad/s³ in the paper's measure) reads no more jerk than
    the straight move between its ends."""
    model = PointRobot(dof=3)
    q0 = np.array([0.1, 0.2, 0.3])
    q1 = q0 + np.array([0.06, -0.03, 0.02])
    kinked = np.array([q0 + [0.03, 0.01, -0.01], q0 + [0.02, -0.04, 0.03]])
    n = MotionSpec().n_waypoints
    assert paper_measure(np.vstack([q0, kinked, q1]), model.vmax, n).max_jerk > 1e3
    straight = paper_measure(np.vstack([q0, q1]), model.vmax, n).max_jerk
    res = plan_segment(model, q0, q1, seed_path=kinked, mode=mode)
    assert res.success
    assert res.measures.max_jerk <= straight + 1e-6


def test_max_jerk_is_exact_on_polynomials() -> None:
    dt = 1 / 250.0
    t = np.arange(0, 251) * dt
    c3 = np.array([0.5, -1.0, 2.0])
    Q3 = np.outer(t**3, c3) + np.outer(t, [1.0, 0.0, -1.0])
    assert max_jerk(t, Q3) == pytest.approx(6 * np.linalg.norm(c3), rel=1e-6)
    c4 = np.array([1.0, 2.0])
    Q4 = np.outer(t**4, c4)
    # the third difference is the jerk 24 c t at the centre of its stencil: max at t_end − 1.5 dt
    expect = 24 * np.linalg.norm(c4) * (t[-1] - 1.5 * dt)
    assert max_jerk(t, Q4) == pytest.approx(expect, rel=1e-6)
    assert max_jerk(t, Q4) == pytest.approx(24 * np.linalg.norm(c4) * t[-1], rel=0.01)
    with pytest.raises(ValueError):
        max_jerk(np.r_[t[:10], t[10:] + 0.001], Q4)


def test_same_inputs_and_seed_give_the_same_result() -> None:
    model = wall_world()
    runs = [plan_segment(model, A, B, rng_seed=7) for _ in range(2)]
    assert runs[0].success and runs[1].success
    np.testing.assert_array_equal(runs[0].Q, runs[1].Q)
    np.testing.assert_array_equal(runs[0].times, runs[1].times)
    assert runs[0].source == runs[1].source
    f1 = plan_bitstar(model, A, B, seed=11)
    f2 = plan_bitstar(model, A, B, seed=11)
    assert f1.success and f2.success
    np.testing.assert_array_equal(f1.path, f2.path)


def test_seed_path_is_used_and_resampled() -> None:
    model = wall_world()
    detour = np.array([A, [-0.3, -0.7], [0.3, -0.7], B])
    res = plan_segment(model, A, B, seed_path=detour)
    assert_valid_trajectory(model, res, A, B)
    assert res.source == "optimizer" and not res.fallback_used
    fast = plan_segment(model, A, B, seed_path=detour[1:-1], mode="fast")
    assert_valid_fast_segment(model, fast, A, B)
    assert fast.source == "seed" and fast.path_length < 0.9 * paper_path_length(detour)
    line = np.array([A, A + 0.1 * (B - A), A + 0.7 * (B - A), B])
    R = resample_path(line, 9)
    np.testing.assert_allclose(R, np.linspace(A, B, 9), atol=1e-12)


def test_dense_checkpoints_bound_the_joint_gap() -> None:
    rng = np.random.default_rng(0)
    for Q in (rng.normal(size=(6, 4)), np.cumsum(rng.normal(size=(400, 4)) * 1e-3, axis=0)):
        C = dense_checkpoints(Q, 0.05)
        assert np.abs(np.diff(C, axis=0)).max() <= 0.05 + 1e-12
        np.testing.assert_array_equal(C[0], Q[0])
        np.testing.assert_array_equal(C[-1], Q[-1])


def test_settings_from_dict() -> None:
    s = MotionSpec.model_validate({"n_waypoints": 30, "safety_margin": 0.01})
    assert s.n_waypoints == 30 and s.validation_resolution == 0.02
    assert MotionSpec.model_validate(s.model_dump()) == s
    with pytest.raises(ValueError, match="waypionts"):
        MotionSpec.model_validate({"waypionts": 10})
    with pytest.raises(ValueError, match="n_waypoints"):
        MotionSpec.model_validate({"n_waypoints": "many"})
    with pytest.raises(ValueError, match="mode"):
        plan_segment(PointRobot(), A, B, mode="turbo")


def _ur5_pairs(world, n_tasks: int = 8, seed: int = 1) -> list[tuple[np.ndarray, np.ndarray]]:
    """Consecutive moves between random shelf tasks (closest valid IK to the previous goal)."""
    from hap_gym.kinematics.robot import pose_from_xyz_rpy
    from hap_gym.scene.reach import valid_ik
    from hap_gym.scene.taskspace import sample_tasks

    spec = world.spec
    home = pose_from_xyz_rpy(spec.home.position, spec.home.rpy)[None]
    q = valid_ik(world, home).configs[0]
    sols = valid_ik(world, sample_tasks(spec, n_tasks, np.random.default_rng(seed)))
    out = []
    for i in range(n_tasks):
        c = sols.of(i)
        if len(c):
            nxt = c[np.argmin(np.abs(c - q).max(axis=1))]
            out.append((q, nxt))
            q = nxt
    return out


def test_ur5_bookshelf_segment_crossing_a_board_is_planned_and_validated(ur5_world) -> None:
    world = ur5_world
    world.set_objects([])
    pairs = _ur5_pairs(world)
    crossing = [(a, b) for a, b in pairs if not check_path(world, np.array([a, b]), 0.02)]
    assert crossing, "expected at least one straight move through the shelf"
    q0, q1 = crossing[0]
    res = plan_segment(world, q0, q1, rng_seed=0, vmax=world.robot.vmax, amax=world.robot.amax)
    assert res.success and res.validated, (res.failure_reason, res.notes)
    assert world.are_valid(densify(res.Q, 0.005)).all()
    v, a = finite_difference_limits(res.times, res.Q)
    assert np.all(v <= world.robot.vmax * 1.02) and np.all(a <= world.robot.amax * 1.05)
    assert res.planning_time_s < 10.0


@pytest.mark.parametrize("mu", [10.0, 1e4])
def test_daqp_and_osqp_solve_the_same_subproblem(mu: float) -> None:
    """The dense soft-constraint QP (DAQP) and the sparse slack QP (OSQP) are one problem."""
    from hap_gym.motion.trajopt import _QP, _DenseQP, _Linearisation, _Points

    model = disc_world()
    s = TrajOptSpec(n_waypoints=8)
    X = np.linspace(A, B, 8)
    pts = _Points(8, 2, s, None)
    lin = _Linearisation(model, pts, X, 0.05, 4, 0.0)
    assert len(lin.d) > 3 and lin.hinge(pts).max() > 0
    dense = _DenseQP(8, 2, pts, s).solve(X, lin, 0.2, mu, model.lower, model.upper)
    sparse = _QP(8, 2, pts, lin.counts, s).solve(X, lin, 0.2, mu, model.lower, model.upper)
    np.testing.assert_allclose(dense, sparse, atol=2e-3)
    assert not np.allclose(dense, X)


def test_compiled_rrt_connect_plans_around_the_shelf(ur5_world) -> None:
    """The fast mode's fallback: a board-crossing move is planned by RRT-Connect on the compiled
    geometry; the path passes PyBullet's dense check; the same generator seed gives the same
    path; an exhausted budget and an invalid goal fail cleanly."""
    from hap_gym.motion.rrt import plan_rrt_connect

    world = ur5_world
    world.set_objects([])
    geo = world.fast_checker
    crossing = [
        (a, b) for a, b in _ur5_pairs(world) if not check_path(world, np.array([a, b]), 0.02)
    ]
    solved = 0
    for q0, q1 in crossing[:4]:
        r = plan_rrt_connect(geo, q0, q1, np.random.default_rng(7), max_samples=3000)
        if not r.success:
            continue
        solved += 1
        np.testing.assert_allclose(r.path[[0, -1]], [q0, q1])
        assert geo.path_free(r.path, 0.02)
        assert check_path(world, r.path, 0.02)
        again = plan_rrt_connect(geo, q0, q1, np.random.default_rng(7), max_samples=3000)
        np.testing.assert_array_equal(r.path, again.path)
    assert solved >= 1
    q0, q1 = crossing[0]
    r = plan_rrt_connect(geo, q0, q1, np.random.default_rng(7), max_samples=1)
    assert not r.success and r.status == "budget_spent" and len(r.path) == 0
    bad = q1.copy()
    bad[1] = -np.pi / 2 + 0.8  # upper arm swung down through the pedestal and floor
    assert not geo.are_valid(bad[None])[0]
    r = plan_rrt_connect(geo, q0, bad, np.random.default_rng(7))
    assert not r.success and r.status == "invalid_goal"


def test_path_free_matches_the_batched_dense_check(ur5_world) -> None:
    world = ur5_world
    geo = world.fast_checker
    rng = np.random.default_rng(11)
    agree = 0
    for _ in range(30):
        P = world.home_solutions[:1] + rng.normal(0, 0.6, (3, world.dof))
        ref = bool(geo.are_valid(densify(P, 0.02)).all())
        assert geo.path_free(P, 0.02) == ref
        agree += ref
    assert 0 < agree < 30


def test_fast_mode_falls_back_to_rrt_connect_on_the_world(ur5_world) -> None:
    world = ur5_world
    world.set_objects([])
    q0, q1 = next(
        (a, b) for a, b in _ur5_pairs(world) if not check_path(world, np.array([a, b]), 0.02)
    )
    res = plan_segment(
        world, q0, q1, spec=MotionSpec(fast_fallback_samples=3000, fast_repair_tries=0),
        mode="fast", rng_seed=1, vmax=world.robot.vmax, amax=world.robot.amax,
    )  # fmt: skip
    assert res.validator == "geometry" and res.fallback_used
    assert res.success and res.source == "fallback"
    # checked at the pipeline's resolution (a grazing RRT path has no clearance to spare)
    assert check_path(world, res.waypoints, 0.02)
    np.testing.assert_allclose(res.Q[[0, -1]], [q0, q1], atol=1e-9)
    # with no budget the fallback cannot connect: the segment fails cleanly
    res = plan_segment(
        world, q0, q1, spec=MotionSpec(fast_fallback_samples=1, fast_repair_tries=0),
        mode="fast", rng_seed=1, vmax=world.robot.vmax, amax=world.robot.amax,
    )  # fmt: skip
    assert not res.success and res.failure_reason == "seed_invalid_and_fallback_failed"
    # by default the blocked straight line is first repaired (one via point, as the optimiser
    # pushes a path out of collision): no fallback needed
    res = plan_segment(world, q0, q1, mode="fast", rng_seed=1)
    assert res.success and res.source == "repair" and not res.fallback_used
    assert check_path(world, res.waypoints, 0.02)


def test_two_via_points_repair_only_where_one_finds_no_detour(ur5_world) -> None:
    """`repair(..., via_points=2)` draws exactly as one via point does until that fails, so where
    one via point is found the path is the same; where none is, the edge's middle is moved aside
    through two via points, and the repaired path is free."""
    world = ur5_world
    world.set_objects([])
    geo = world.fast_checker
    (a0, b0), (a1, b1) = _ur5_pairs(world, 12, 1)[:2]
    one = [
        repair(geo, np.array(p), 0.02, np.random.default_rng(5), 60) for p in ((a0, b0), (a1, b1))
    ]
    two = [
        repair(geo, np.array(p), 0.02, np.random.default_rng(5), 60, via_points=2)
        for p in ((a0, b0), (a1, b1))
    ]
    assert not check_path(geo, np.array([a0, b0]), 0.02)
    assert one[0] is not None and len(one[0]) == 3 and np.array_equal(one[0], two[0])
    assert one[1] is None and two[1] is not None and len(two[1]) == 4
    np.testing.assert_array_equal(two[1][[0, -1]], [a1, b1])
    assert check_path(geo, two[1], 0.02) and check_path(world, two[1], 0.02)
    with pytest.raises(ValidationError, match="fast_repair_via_points"):
        MotionSpec(fast_repair_via_points=3)


#: outcomes of `plan_segment` on fixed inputs and seeds, recorded when fast mode became full
#: mode's stand-in (straight line first, shortcut seeds, repair, TOPP-RA) and full mode ran to
#: TrajOpt's convergence (issue 20): success, fallback_used, source, failure, waypoint count,
#: path length, column sums of the waypoints (both to 1e-6)
PINNED = {
    "free_full_straight": (True, False, "straight", None, 2, 1.24499, [0.1, -0.1, 0.5]),
    "free_full_optimizer": (True, False, "optimizer", None, 20, 1.24499, [1.0, -1.0, 5.0]),
    "free_fast_seed": (True, False, "straight", None, 2, 1.24499, [0.1, -0.1, 0.5]),
    "disc_full": (True, False, "optimizer", None, 20, 1.647361, [-0.0, -1.9]),
    "wall_full": (True, True, "fallback+optimizer", None, 20, 1.819118, [-0.0, -4.2]),
    "wall_fast": (True, True, "fallback", None, 12, 1.775755, [-0.830978, -2.319733]),
    "wall_full_detour": (True, False, "optimizer", None, 20, 1.819118, [-0.0, -4.2]),
    "wall_fast_detour": (True, False, "seed", None, 9, 1.817035, [1.859872, -1.70936]),
    "wall_goal_inside": (False, False, "", 'goal_invalid', 0, None, []),
    "ring_unreachable": (False, True, "", 'optimizer_and_fallback_failed', 0, None, []),
    "ring_unreachable_fast": (False, True, "", 'seed_invalid_and_fallback_failed', 0, None, []),
    "ur5_0_full": (
        True, False, "optimizer", None, 20, 1.595904,
        [-8.34935, -40.196939, 44.879215, -4.301798, 20.987494, -31.415949],
    ),
    "ur5_0_fast": (
        True, False, "repair", None, 8, 1.632721,
        [-3.727443, -15.797134, 18.193974, -1.925746, 8.313903, -12.844953],
    ),
    "ur5_2_full": (
        True, True, "fallback+optimizer", None, 20, 3.790463,
        [-14.327393, -30.511269, 38.959887, -9.744813, 27.04115, -31.415876],
    ),
    "ur5_2_fast": (
        True, True, "fallback", None, 13, 4.812246,
        [-9.826012, -17.355396, 22.777359, -2.822864, 11.425284, -18.938227],
    ),
}  # fmt: skip


def _pinned_cases(ur5_world) -> dict:
    """name -> (model, q_start, q_goal, seed_path, (spec, mode), rng_seed) of every `PINNED`
    entry."""
    ring = PointRobot(
        dof=2,
        spheres=[
            (np.array([0.5 + 0.25 * np.cos(a), 0.25 * np.sin(a)]), 0.08)
            for a in np.arange(0.0, 2 * np.pi, 0.3)
        ],
    )
    detour = np.array([A, [-0.3, -0.7], [0.3, -0.7], B])
    free, q0, q1 = PointRobot(dof=3), np.array([-0.5, 0.2, 0.1]), np.array([0.6, -0.3, 0.4])
    full, fast = (MotionSpec(), "full"), (MotionSpec(), "fast")
    no_shortcut = (MotionSpec(straight_shortcut=False), "full")
    short_fallback = (MotionSpec(fallback_time_limit=0.3), "full")
    inside, ring_goal = np.array([0.0, 0.2]), np.array([0.5, 0.0])
    cases = {
        "free_full_straight": (free, q0, q1, None, full, 0),
        "free_full_optimizer": (free, q0, q1, None, no_shortcut, 0),
        "free_fast_seed": (free, q0, q1, None, fast, 0),
        "disc_full": (disc_world(), A, B, None, full, 0),
        "wall_full": (wall_world(), A, B, None, full, 3),
        "wall_fast": (wall_world(), A, B, None, fast, 3),
        "wall_full_detour": (wall_world(), A, B, detour, full, 0),
        "wall_fast_detour": (wall_world(), A, B, detour[1:-1], fast, 0),
        "wall_goal_inside": (wall_world(), A, inside, None, full, 0),
        "ring_unreachable": (ring, A, ring_goal, None, short_fallback, 0),
        "ring_unreachable_fast": (ring, A, ring_goal, None, fast, 0),
    }
    ur5_world.set_objects([])
    pairs = _ur5_pairs(ur5_world)
    fast_rrt = (MotionSpec(fast_fallback_samples=3000), "fast")
    for i in (0, 2):
        cases[f"ur5_{i}_full"] = (ur5_world, *pairs[i], None, full, 0)
        cases[f"ur5_{i}_fast"] = (ur5_world, *pairs[i], None, fast_rrt, 1)
    return cases


def test_segment_outcomes_are_pinned(ur5_world) -> None:
    """Fast and full mode, straight line, optimiser, BIT* (toy) and RRT-Connect (UR5) fallbacks,
    failures: the same outcomes and paths as before the pipeline was restructured."""
    cases = _pinned_cases(ur5_world)
    assert cases.keys() == PINNED.keys()
    for name, (model, q0, q1, seed_path, settings, rng_seed) in cases.items():
        kw = {"vmax": model.robot.vmax, "amax": model.robot.amax} if model is ur5_world else {}
        spec, mode = settings
        res = plan_segment(model, q0, q1, seed_path, spec, mode, rng_seed, **kw)
        success, fallback, source, failure, n, length, sums = PINNED[name]
        got = (res.success, res.fallback_used, res.source, res.failure_reason, len(res.waypoints))
        assert got == (success, fallback, source, failure, n), name
        if success:
            assert res.path_length == pytest.approx(length, abs=2e-6), name
            np.testing.assert_allclose(res.waypoints.sum(axis=0), sums, atol=2e-6, err_msg=name)


def test_optional_capabilities_are_asked_through_the_protocols(ur5_world) -> None:
    """The toy model offers none of them; the world offers its compiled twin, which offers path
    checks and kernel arrays (what sends fast mode to RRT-Connect rather than BIT*)."""
    from hap_gym.motion import CollisionModel, compiled, path_checker, planning_model

    toy = wall_world()
    assert isinstance(toy, CollisionModel) and isinstance(ur5_world, CollisionModel)
    assert planning_model(toy) is toy and compiled(toy) is None and path_checker(toy) is None
    geo = planning_model(ur5_world)
    assert geo is ur5_world.fast_checker and geo is not ur5_world
    assert compiled(ur5_world) is None and path_checker(ur5_world) is None
    assert compiled(geo) is geo and path_checker(geo) is geo


class _Slowed:
    """`model` whose every validity call first sleeps: the same answers on a loaded machine."""

    def __init__(self, model: PointRobot, delay_s: float) -> None:
        self.model, self.delay_s = model, delay_s
        self.dof, self.lower, self.upper = model.dof, model.lower, model.upper

    def are_valid(self, Q: np.ndarray) -> np.ndarray:
        time.sleep(self.delay_s)
        return self.model.are_valid(Q)


def _ring() -> tuple[PointRobot, np.ndarray]:
    """A goal inside a closed ring of overlapping discs: valid but unreachable."""
    angles = np.arange(0.0, 2 * np.pi, 0.3)
    ring = [(np.array([0.5 + 0.25 * np.cos(a), 0.25 * np.sin(a)]), 0.08) for a in angles]
    return PointRobot(dof=2, spheres=ring), np.array([0.5, 0.0])


def test_bitstar_work_budget_stops_at_the_same_search_under_any_load() -> None:
    # a doomed move spends the whole budget; the wall-clock limit (1 ms) is not used
    model, goal = _ring()
    runs = [
        plan_bitstar(m, A, goal, time_limit=1e-3, max_checks=3000, seed=5)
        for m in (model, _Slowed(model, 2e-4))
    ]
    assert [r.success for r in runs] == [False, False]
    assert runs[0].checks == runs[1].checks
    assert 3000 <= runs[0].checks < 3000 + 200  # stops within one edge (≤ 2√2/0.02 points)
    assert runs[1].time_s > runs[0].time_s  # the slowed run did take longer
    # a solvable move that keeps improving to the budget returns the same path under load
    wall = wall_world()
    paths = [
        plan_bitstar(m, A, B, max_checks=4000, stop_at_first=False, seed=5, simplify="none")
        for m in (wall, _Slowed(wall, 2e-4))
    ]
    assert paths[0].success and paths[1].success and paths[0].raw_vertices > 2
    np.testing.assert_array_equal(paths[0].path, paths[1].path)
    assert paths[0].checks == paths[1].checks >= 4000
    with pytest.raises(ValueError, match="max_checks"):
        plan_bitstar(wall, A, B, max_checks=0)


def test_full_mode_fallback_runs_on_the_settings_work_budget() -> None:
    model, goal = _ring()
    s = MotionSpec(fallback_time_limit=1e-3, fallback_max_checks=2500)
    res = plan_segment(model, A, goal, spec=s)
    assert not res.success and res.fallback_used
    assert res.failure_reason == "optimizer_and_fallback_failed"
    assert res.fallback_time_s > s.fallback_time_limit  # the budget, not the 1 ms wall clock


def test_motion_settings_replace_validated_fields_and_name_a_bad_one() -> None:
    base = MotionSpec()
    new = with_motion_settings(base, {"fallback_max_checks": 123, "shortcut_attempts": 7})
    assert (new.fallback_max_checks, new.shortcut_attempts) == (123, 7)
    assert new.model_copy(update={"fallback_max_checks": None, "shortcut_attempts": 60}) == base
    assert with_motion_settings(base, None) is base
    with pytest.raises(ValueError, match=r"motion_settings\.fallback_max_chex: Extra inputs"):
        with_motion_settings(base, {"fallback_max_chex": 1})
    with pytest.raises(ValueError, match=r"env\.fallback_max_checks: Input should be greater"):
        with_motion_settings(base, {"fallback_max_checks": 0}, where="env")
    with pytest.raises(ValueError, match="distance_margin must be >= safety_margin"):
        with_motion_settings(base, {"distance_margin": 0.01})
