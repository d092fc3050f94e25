"""Tests for the baseline sequencers' numpy cores (RoboTSP, Cluster-RTSP, greedy, X-means)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from hap_gym.sequencing.cluster_rtsp import (
    CLUSTER_RTSP_WEIGHTS_6DOF,
    best_fit_selection,
    cluster_rtsp_sequence,
    default_cluster_weights,
)
from hap_gym.sequencing.clustering import _spherical_bic, xmeans
from hap_gym.sequencing.greedy import greedy_sequence
from hap_gym.sequencing.robotsp import robotsp_sequence, weighted_max_distance

DOF = 6
Q_HOME = np.deg2rad([0.0, -20.0, 130.0, 0.0, 70.0, 0.0])
VMAX = np.array([3.0, 2.5, 3.0, 6.0, 6.0, 9.0])


def random_ik_sets(m: int, k: int, seed: int, dof: int = DOF) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(-np.pi, np.pi, (k, dof)) for _ in range(m)]


def assert_valid_assignment(order, configs, config_indices, ik_sets, expected_tasks) -> None:
    assert sorted(order) == sorted(expected_tasks)
    assert len(set(order)) == len(order)
    assert configs.shape == (len(order), ik_sets[0].shape[1] if len(ik_sets[0]) else DOF)
    for task, q, j in zip(order, configs, config_indices, strict=True):
        np.testing.assert_array_equal(q, ik_sets[task][j])


# ------------------------------------------------------------------------------------- RoboTSP


def weighted_max_path_cost(path: list[np.ndarray], w: np.ndarray) -> float:
    """Independent scalar evaluation of sum_l max_i w_i |x_i - y_i| along a path."""
    return float(sum(max(w * abs(a - b)) for a, b in zip(path[:-1], path[1:], strict=True)))


def test_robotsp_assignment_is_optimal_against_brute_force() -> None:
    w = 1.0 / VMAX
    for seed in range(4):
        rng = np.random.default_rng(seed)
        m = 3 + seed % 2
        ik = [rng.uniform(-2, 2, (int(rng.integers(2, 4)), DOF)) for _ in range(m)]
        pos = rng.uniform(-1, 1, (m, 3))
        res = robotsp_sequence(pos, ik, Q_HOME, VMAX, np.zeros(3))
        costs = {
            choice: weighted_max_path_cost(
                [Q_HOME, *(ik[t][j] for t, j in zip(res.order, choice, strict=True)), Q_HOME], w
            )
            for choice in itertools.product(*(range(ik[t].shape[0]) for t in res.order))
        }
        assert res.cspace_cost == pytest.approx(min(costs.values()), rel=1e-12)
        assert costs[tuple(res.config_indices)] == pytest.approx(res.cspace_cost, rel=1e-12)
        assert_valid_assignment(res.order, res.configs, res.config_indices, ik, range(m))


def test_weighted_max_distance() -> None:
    x = np.array([[0.0, 0.0], [1.0, 2.0]])
    y = np.array([[1.0, -1.0]])
    np.testing.assert_allclose(weighted_max_distance(x, y, np.array([2.0, 0.5])), [[2.0], [1.5]])


def test_robotsp_task_tour_follows_geometry() -> None:
    angles = np.linspace(0, 2 * np.pi, 9, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles), np.zeros(9)], axis=1)
    shuffle = np.random.default_rng(0).permutation(8)
    # Home is ring point 0; tasks are the other ring points in shuffled index order.
    pos = ring[1:][shuffle]
    ik = random_ik_sets(8, 2, 1)
    res = robotsp_sequence(pos, ik, Q_HOME, VMAX, ring[0])
    ring_index = [int(shuffle[t]) + 1 for t in res.order]
    assert ring_index in (list(range(1, 9)), list(range(8, 0, -1)))
    assert res.task_space_cost == pytest.approx(9 * np.linalg.norm(ring[1] - ring[0]))


def test_robotsp_reports_unreachable_and_times() -> None:
    ik = random_ik_sets(5, 3, 2)
    ik[1] = np.zeros((0, DOF))
    ik[4] = np.array([])
    res = robotsp_sequence(
        np.random.default_rng(0).uniform(size=(5, 3)), ik, Q_HOME, VMAX, np.zeros(3)
    )
    assert res.unreachable == [1, 4]
    assert sorted(res.order) == [0, 2, 3]
    assert min(res.tsp_time_s, res.metric_time_s, res.assignment_time_s) >= 0
    assert res.total_time_s >= res.tsp_time_s + res.metric_time_s + res.assignment_time_s


def test_robotsp_no_reachable_tasks() -> None:
    res = robotsp_sequence(np.zeros((2, 3)), [np.zeros((0, DOF))] * 2, Q_HOME, VMAX, np.zeros(3))
    assert res.order == [] and res.unreachable == [0, 1]
    assert res.configs.shape == (0, DOF) and res.cspace_cost == 0.0


def test_robotsp_bad_input() -> None:
    ik = random_ik_sets(2, 2, 0)
    with pytest.raises(ValueError, match="vmax"):
        robotsp_sequence(np.zeros((2, 3)), ik, Q_HOME, -VMAX, np.zeros(3))
    with pytest.raises(ValueError, match="ik_sets"):
        robotsp_sequence(np.zeros((3, 3)), ik, Q_HOME, VMAX, np.zeros(3))
    with pytest.raises(ValueError, match=r"ik_sets\[1\]"):
        robotsp_sequence(np.zeros((2, 3)), [ik[0], np.zeros((2, 5))], Q_HOME, VMAX, np.zeros(3))


# ------------------------------------------------------------------------------------- X-means


def test_spherical_bic_matches_direct_likelihood() -> None:
    rng = np.random.default_rng(2)
    x = rng.standard_normal((30, 3))
    labels = (x[:, 0] > 0).astype(np.intp)
    centers = np.vstack([x[labels == c].mean(axis=0) for c in range(2)])
    r, d, k = 30, 3, 2
    var = np.sum((x - centers[labels]) ** 2) / (d * (r - k))
    log_l = sum(
        np.log(np.mean(labels == labels[i]))
        + multivariate_normal.logpdf(x[i], centers[labels[i]], var * np.eye(d))
        for i in range(r)
    )
    expected = log_l - 0.5 * ((k - 1) + k * d + 1) * np.log(r)
    assert _spherical_bic(x, labels, centers) == pytest.approx(expected, rel=1e-10)


def test_xmeans_finds_separated_blobs() -> None:
    rng = np.random.default_rng(0)
    centres = rng.uniform(-10, 10, (5, 3))
    x = np.vstack([c + 0.3 * rng.standard_normal((40, 3)) for c in centres])
    fit = xmeans(x, 2, 20, np.ones(3), np.random.default_rng(0))
    assert fit.k == 5
    assert sorted(fit.sizes.tolist()) == [40] * 5
    for blob in range(5):
        assert len(set(fit.labels[40 * blob : 40 * (blob + 1)].tolist())) == 1


def test_xmeans_handles_duplicates_and_few_points() -> None:
    x = np.vstack([np.zeros((5, 2)), np.ones((3, 2))])
    fit = xmeans(x, 8, 100, np.ones(2), np.random.default_rng(0))
    assert fit.k == 2
    assert sorted(fit.sizes.tolist()) == [3, 5]
    fit1 = xmeans(np.ones((4, 2)), 3, 10, np.ones(2), np.random.default_rng(0))
    assert fit1.k == 1 and fit1.sizes.tolist() == [4]


def test_xmeans_respects_kmax() -> None:
    rng = np.random.default_rng(1)
    x = np.vstack([c + 0.1 * rng.standard_normal((20, 2)) for c in rng.uniform(-20, 20, (8, 2))])
    assert xmeans(x, 2, 4, np.ones(2), np.random.default_rng(0)).k <= 4


# -------------------------------------------------------------------------------- Cluster-RTSP


def test_default_cluster_weights() -> None:
    np.testing.assert_array_equal(default_cluster_weights(6), CLUSTER_RTSP_WEIGHTS_6DOF)
    w7 = default_cluster_weights(7)
    assert w7.sum() == pytest.approx(1.0)
    assert np.all(np.diff(w7) < 0)


def test_best_fit_prefers_the_consensus_configuration() -> None:
    rng = np.random.default_rng(0)
    base = rng.uniform(-0.2, 0.2, (12, DOF))
    ik = [np.vstack([b, b + 3.0]) for b in base]  # each task: one near the others, one far
    ik[5] = ik[5][::-1].copy()  # the good configuration is not always row 0
    chosen = best_fit_selection(ik, np.zeros(DOF), default_cluster_weights(DOF), seed=0)
    assert chosen == [0] * 5 + [1] + [0] * 6


def test_cluster_rtsp_one_config_per_task_each_visited_once() -> None:
    ik = random_ik_sets(14, 6, 3)
    ik[2] = np.zeros((0, DOF))
    res = cluster_rtsp_sequence(ik, Q_HOME, seed=0)
    assert res.unreachable == [2]
    assert_valid_assignment(res.order, res.configs, res.config_indices, ik, set(range(14)) - {2})
    assert 1 <= res.n_clusters <= 13
    assert sorted(res.cluster_order) == list(range(res.n_clusters))
    pts = np.vstack([Q_HOME, res.configs, Q_HOME])
    assert res.cspace_cost == pytest.approx(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def test_cluster_rtsp_visits_clusters_contiguously() -> None:
    rng = np.random.default_rng(4)
    centres = np.array([[2.0] * DOF, [-2.0] * DOF, [2.0, -2.0] * 3])
    group = rng.integers(3, size=18)
    ik = [centres[g] + 0.05 * rng.standard_normal((3, DOF)) for g in group]
    res = cluster_rtsp_sequence(ik, np.zeros(DOF), DOF * [1.0 / DOF], kmin_cluster=2, seed=1)
    visited_groups = [int(group[t]) for t in res.order]
    runs = [g for g, _ in itertools.groupby(visited_groups)]
    assert len(runs) == 3 and sorted(runs) == [0, 1, 2]


def test_cluster_rtsp_single_config_cluster_guard() -> None:
    rng = np.random.default_rng(5)
    ik = [0.05 * rng.standard_normal((4, DOF)) for _ in range(6)]
    ik.append(np.full((1, DOF), 3.0))  # an isolated task with one configuration
    res = cluster_rtsp_sequence(ik, np.zeros(DOF), seed=0, kmin_cluster=2)
    assert sorted(res.order) == list(range(7))


def test_cluster_rtsp_is_deterministic_under_seed() -> None:
    ik = random_ik_sets(12, 5, 6)
    a = cluster_rtsp_sequence(ik, Q_HOME, seed=3)
    b = cluster_rtsp_sequence(ik, Q_HOME, seed=3)
    assert a.order == b.order and a.config_indices == b.config_indices
    np.testing.assert_array_equal(a.configs, b.configs)


def test_cluster_rtsp_degenerate_inputs() -> None:
    res = cluster_rtsp_sequence([np.zeros((0, DOF))], Q_HOME)
    assert res.order == [] and res.unreachable == [0]
    one = cluster_rtsp_sequence([np.ones((3, DOF))], Q_HOME)
    assert one.order == [0] and one.n_clusters == 1
    with pytest.raises(ValueError, match="weights"):
        cluster_rtsp_sequence([np.ones((3, DOF))], Q_HOME, np.ones(4))


# -------------------------------------------------------------------------------------- Greedy


def test_greedy_visits_every_reachable_task_once_nearest_first() -> None:
    line = np.linspace(0.0, 1.0, 6)
    ik = [np.vstack([np.full(DOF, x), np.full(DOF, 10.0 + x)]) for x in line]
    perm = [3, 0, 5, 1, 4, 2]
    ik = [ik[p] for p in perm] + [np.zeros((0, DOF))]
    res = greedy_sequence(ik, np.full(DOF, -0.5), np.zeros(DOF))
    assert res.unreachable == [6]
    assert [perm[t] for t in res.order] == list(range(6))
    assert res.config_indices == [0] * 6
    assert_valid_assignment(res.order, res.configs, res.config_indices, ik, range(6))


def test_greedy_random_instance() -> None:
    ik = random_ik_sets(20, 4, 8)
    res = greedy_sequence(ik, Q_HOME, Q_HOME)
    assert_valid_assignment(res.order, res.configs, res.config_indices, ik, range(20))
    first = np.array([np.linalg.norm(s - Q_HOME, axis=1).min() for s in ik])
    assert res.order[0] == int(np.argmin(first))
