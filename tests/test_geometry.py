"""The compiled geometry model: analytic distances, agreement with PyBullet, gradients."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from hap_gym.scene.geometry import BOX, CYLINDER, SPHERE, pair_distance, urdf_collision_shapes
from hap_gym.scene.taskspace import sample_objects


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _dist(ta, pa, Ra, ca, tb, pb, Rb, cb):
    out = np.empty(9)
    d = pair_distance(
        ta, np.asarray(pa, float), np.asarray(Ra, float), np.asarray(ca, float),
        tb, np.asarray(pb, float), np.asarray(Rb, float), np.asarray(cb, float), out,
    )  # fmt: skip
    return d, out[:3], out[3:6], out[6:]


I = np.eye(3)


def test_analytic_separation_distances():
    # sphere above a box face, and off a box corner
    d, pa, pb, n = _dist(SPHERE, (0.1, 0, 0), I, (0, 0, 0.5), BOX, (0.2, 0.3, 0.25), I, (0, 0, 0))
    assert d == pytest.approx(0.15, rel=1e-5, abs=1e-6)
    assert np.allclose(n, [0, 0, 1], atol=1e-6) and np.allclose(pb, [0, 0, 0.25], atol=1e-4)
    d, *_ = _dist(SPHERE, (0.1, 0, 0), I, (0.5, 0.6, 0.55), BOX, (0.2, 0.3, 0.25), I, (0, 0, 0))
    assert d == pytest.approx(np.linalg.norm([0.3, 0.3, 0.3]) - 0.1, rel=1e-5, abs=1e-6)
    # two parallel cylinders side by side; a cylinder lying across another (rim to side)
    d, *_ = _dist(CYLINDER, (0.05, 0.2, 0), I, (0.3, 0, 0), CYLINDER, (0.07, 0.1, 0), I, (0, 0, 0))
    assert d == pytest.approx(0.18, rel=1e-5, abs=1e-6)
    Ry = _rot([0, 1, 0], np.pi / 2)  # axis along x
    d, *_ = _dist(CYLINDER, (0.05, 0.2, 0), Ry, (0, 0, 0.4), CYLINDER, (0.07, 0.1, 0), I, (0, 0, 0))
    assert d == pytest.approx(0.4 - 0.05 - 0.1, rel=1e-5, abs=1e-6)
    # a tilted box's corner above a plane-like board
    Rt = _rot([1, 1, 0], 0.7)
    half = np.array([0.05, 0.08, 0.1])
    lowest = (np.abs(Rt) @ half)[2]
    d, *_ = _dist(BOX, half, Rt, (0, 0, 0.5), BOX, (1.0, 1.0, 0.01), I, (0, 0, 0))
    assert d == pytest.approx(0.5 - lowest - 0.01, rel=1e-5, abs=1e-6)


def test_overlap_is_negative_with_an_escaping_normal():
    # a vertical cylinder pushed 2 cm into a board from above: depth 2 cm, normal up
    board = (BOX, (0.5, 0.5, 0.01), I, (0, 0, 0))
    d, pa, pb, n = _dist(CYLINDER, (0.05, 0.1, 0), I, (0, 0, 0.09), *board)
    assert d == pytest.approx(-0.02, rel=1e-5, abs=1e-6)
    assert np.allclose(n, [0, 0, 1], atol=1e-9)
    # concentric: still negative and finite
    d, *_ = _dist(SPHERE, (0.1, 0, 0), I, (0, 0, 0), BOX, (0.1, 0.1, 0.1), I, (0, 0, 0))
    assert -0.25 < d < 0


def test_random_pairs_match_sampled_surfaces():
    """GJK distances equal the brute-force minimum over dense samples of both shapes."""
    rng = np.random.default_rng(4)
    checked = 0
    for _ in range(25):
        Ra, Rb = _rot(rng.normal(size=3), rng.uniform(0, 3)), _rot(rng.normal(size=3), 1.0)
        ca = rng.normal(size=3) * 0.3
        pa, pb = (0.05, 0.12, 0), (0.1, 0.07, 0.04)
        d, xa, xb, n = _dist(CYLINDER, pa, Ra, ca, BOX, pb, Rb, (0, 0, 0))
        # samples of the cylinder surface and the box surface
        u = rng.uniform(0, 2 * np.pi, 4000)
        z = rng.uniform(-pa[1], pa[1], 4000)
        cyl = np.c_[pa[0] * np.cos(u), pa[0] * np.sin(u), z] @ Ra.T + ca
        g = rng.uniform(-1, 1, (6000, 3))
        face = rng.integers(0, 3, 6000)
        g[np.arange(6000), face] = np.sign(g[np.arange(6000), face])
        box = (g * np.asarray(pb)) @ Rb.T
        ref = float(cKDTree(box).query(cyl)[0].min())
        if d > 0.01:
            # the sampled minimum is above the true one by at most the sample spacing
            assert d <= ref + 1e-9
            assert ref - d < 0.02
            assert np.linalg.norm(xa - xb) == pytest.approx(d, abs=1e-7)
            checked += 1
    assert checked >= 20, checked  # the seed gives separated pairs (25 of 25): the check ran


def test_agrees_with_pybullet_on_random_configurations(ur5_world, sawyer_world):
    """The same primitives as the PyBullet scene: validity agrees except within half a
    millimetre of contact (where the compiled model is the conservative one), and separation
    distances agree to a millimetre."""
    for world in (ur5_world, sawyer_world):
        rng = np.random.default_rng(2)
        world.set_objects(sample_objects(world.spec, rng))
        try:
            Q = rng.uniform(world.lower, world.upper, size=(400, world.dof))
            vb = world.are_valid_bullet(Q)
            vg = world.geometry.are_valid(Q)
            assert not np.any(vg & ~vb), "compiled model accepted a configuration PyBullet rejects"
            ib, db, _ = world.distance_terms_bullet(Q, 0.01)
            mb = np.full(len(Q), np.inf)
            np.minimum.at(mb, ib, db)
            disagree = np.flatnonzero(vb != vg)
            assert len(disagree) <= 0.03 * len(Q)
            assert np.all(mb[disagree] < 1e-3)
            ib, db, _ = world.distance_terms_bullet(Q, 0.05)
            ig, dg, _ = world.distance_terms(Q, 0.05)
            mb = np.full(len(Q), np.inf)
            mg = np.full(len(Q), np.inf)
            np.minimum.at(mb, ib, db)
            np.minimum.at(mg, ig, dg)
            sep = (mb > 0.003) & (mb < 0.04)
            assert sep.sum() > 20
            assert np.max(np.abs(mb[sep] - mg[sep])) < 1e-3
        finally:
            world.set_objects([])


def test_gradients_match_finite_differences(sawyer_world):
    world = sawyer_world
    rng = np.random.default_rng(5)
    Q = world.home_solutions[:1] + rng.normal(0, 0.4, (200, world.dof))
    idx, d, g = world.distance_terms(Q, 0.05)
    sep = np.flatnonzero(d > 0.005)[:30]
    assert len(sep) >= 10
    h = 1e-4
    for r in sep:
        q = Q[idx[r]]
        for j in range(world.dof):
            e = np.zeros(world.dof)
            e[j] = h
            ip, dp, _ = world.distance_terms((q + e)[None], 0.2)
            im, dm, _ = world.distance_terms((q - e)[None], 0.2)
            # the row of the same pair is the one closest to d[r]
            fd = (dp[np.argmin(np.abs(dp - d[r]))] - dm[np.argmin(np.abs(dm - d[r]))]) / (2 * h)
            assert fd == pytest.approx(g[r, j], abs=2e-3)


def test_unsupported_collision_geometry_is_named(tmp_path):
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(
        '<robot name="a"><link name="l0"><collision><geometry><mesh filename="x.stl"/>'
        "</geometry></collision></link></robot>"
    )
    with pytest.raises(ValueError, match=r"arm.urdf: link 'l0'.*'mesh' is not supported"):
        urdf_collision_shapes(urdf)


def test_world_validity_requires_both_models(ur5_world):
    world = ur5_world
    rng = np.random.default_rng(8)
    Q = rng.uniform(world.lower, world.upper, size=(300, world.dof))
    both = world.are_valid_bullet(Q) & world.geometry.are_valid(Q)
    np.testing.assert_array_equal(world.are_valid(Q), both)
    assert world.is_valid(Q[np.argmax(both)]) and not world.is_valid(Q[np.argmin(both)])


def test_batched_segment_check_matches_the_per_configuration_check(ur5_world):
    """`segments_free` (compiled, coarse to fine, ends not checked) gives the verdict of checking
    every interior point of the interpolation `interpolated_segment_checker` uses, one by one."""
    from hap_gym.hap.decompose import interpolated_segment_checker

    world = ur5_world
    geo = world.geometry
    rng = np.random.default_rng(9)
    world.set_objects(sample_objects(world.spec, rng))
    try:
        A = world.home_solutions[0] + rng.normal(0, 0.7, (1500, world.dof))
        B = A + rng.normal(0, 0.25, (1500, world.dof))
        A, B = np.clip(A, world.lower, world.upper), np.clip(B, world.lower, world.upper)
        ref = interpolated_segment_checker(geo.are_valid, 0.05)(A, B)
        assert 0.2 < ref.mean() < 0.9
        np.testing.assert_array_equal(geo.segments_free(A, B, 0.05), ref)
        np.testing.assert_array_equal(geo.segments_free(A, B, 0.05, parallel=True), ref)
        np.testing.assert_array_equal(geo.collision_free(A, parallel=True), geo.collision_free(A))
        # ends are not checked; an end outside the limits blocks the segment
        q = world.home_solutions[0]
        assert geo.segments_free(q[None], q[None] + 1e-3, 0.05)[0]
        out = q.copy()
        out[2] = 4.0
        assert not geo.segments_free(q[None], out[None], 0.05)[0]
    finally:
        world.set_objects([])


def test_yes_no_check_is_the_verdict_of_every_pair(ur5_world, sawyer_world):
    """`collision_free` (which tries the pair that failed last first, skips obstacles away from
    the robot's AABB and stops GJK once its simplex holds the origin) answers as the exact
    signed distance of every robot-shape / obstacle pair (the base and the static scene
    excepted) and every checked self pair would, at clearance 0 and 1 cm, along a random walk
    (consecutive configurations tend to fail on the same pair)."""
    from hap_gym.scene.geometry import _pose_shapes, workspace

    for world in (ur5_world, sawyer_world):
        rng = np.random.default_rng(5)
        world.set_objects(sample_objects(world.spec, rng))
        try:
            geo = world.geometry
            G = geo.kernel_args()
            q = world.home_solutions[0]
            walk = [q]
            for _ in range(239):
                walk.append(
                    np.clip(walk[-1] + rng.normal(0, 0.08, world.dof), geo.lower, geo.upper)
                )
            Q = np.array(walk)
            W = workspace(world.dof, geo.n_shapes)
            nearest = np.full(len(Q), np.inf)
            w = np.empty(9)
            for b, qb in enumerate(Q):
                _pose_shapes(qb, G, W)
                Rs, ts = W[3], W[4]
                d = [
                    pair_distance(
                        G.s_type[s],
                        G.s_par[s],
                        Rs[s],
                        ts[s],
                        G.o_type[o],
                        G.o_par[o],
                        G.o_R[o],
                        G.o_t[o],
                        w,
                    )  # fmt: skip
                    for s in range(geo.n_shapes)
                    for o in range(len(G.o_type))
                    if not (G.s_joint[s] == 0 and G.o_static[o])
                ]
                d += [
                    pair_distance(
                        G.s_type[a],
                        G.s_par[a],
                        Rs[a],
                        ts[a],
                        G.s_type[c],
                        G.s_par[c],
                        Rs[c],
                        ts[c],
                        w,
                    )
                    for a, c in G.pairs
                ]
                nearest[b] = min(d)
            for clearance in (0.0, 0.01):
                expected = nearest >= clearance
                assert 0.15 < expected.mean() < 0.85, (world.spec.name, clearance, expected.mean())
                np.testing.assert_array_equal(geo.collision_free(Q, clearance), expected)
        finally:
            world.set_objects([])
