"""The paper's trajectory measures (hap_gym.motion.measure): max-velocity time law, jerk by finite
differences on the waypoint grid."""

from __future__ import annotations

import numpy as np
import pytest

from hap_gym.motion.measure import (
    jerk_norms,
    paper_measure,
    sampled_max_jerk,
    subdivide,
    vmax_times,
)
from hap_gym.motion.timing import dedupe_path, max_jerk

A = 0.2  # joint 1's amplitude: A·π < 1, so joint 0 is the limiting joint everywhere


def smooth(n: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)
    return np.c_[s, A * np.sin(np.pi * s)]


def length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def kinked() -> np.ndarray:
    """A V of the same C-space length as the smooth curve."""
    L = length(smooth(20001))
    h = np.sqrt((L / 2) ** 2 - 0.25)
    return np.array([[0.0, 0.0], [0.5, h], [1.0, 0.0]])


def test_time_law_limiting_joint():
    P = np.array([[0.0, 0.0], [1.0, 0.5], [1.5, 2.5]])
    t = vmax_times(P, [1.0, 2.0])
    assert t == pytest.approx([0.0, 1.0, 2.0])  # joint 0 limits the first piece, joint 1 the second
    assert paper_measure(P, [1.0, 2.0]).exec_time_s == pytest.approx(2.0)


def test_equal_length_kinked_reads_higher_than_smooth():
    assert length(kinked()) == pytest.approx(length(smooth(20001)), rel=1e-6)
    s = paper_measure(smooth(16), 1.0, 16)
    k = paper_measure(kinked(), 1.0, 16)
    assert s.points == k.points == 16
    assert s.exec_time_s == pytest.approx(k.exec_time_s)  # same time, different shape
    assert k.max_jerk > 10 * s.max_jerk


def test_smooth_figure_converges_on_the_waypoint_grid():
    """Stated tolerance: within 10 % of the analytic jerk at 16 waypoints, 5 % from 32 to 64."""
    analytic = A * np.pi**3  # t = s, q1''' = -A π³ cos(π t)
    j = {n: paper_measure(smooth(n), 1.0).max_jerk for n in (16, 32, 64)}
    assert j[16] == pytest.approx(analytic, rel=0.10)
    assert j[64] == pytest.approx(j[32], rel=0.05)
    assert j[64] == pytest.approx(analytic, rel=0.01)


def test_corner_reads_as_an_impulse():
    """The law's jerk at a corner is an impulse: on the grid it grows as n² (stated form)."""
    j = {n: paper_measure(kinked(), 1.0, n).max_jerk for n in (16, 32, 64)}
    assert 3.0 < j[32] / j[16] < 5.0 and 3.0 < j[64] / j[32] < 5.0


def test_uniform_sampling_is_rate_dependent():
    """Why the measure does not sample the law at a rate: every waypoint reads ∝ rate²."""
    for path in (kinked(), smooth(16)):
        a, b = sampled_max_jerk(path, 1.0, 100), sampled_max_jerk(path, 1.0, 200)
        assert 3.5 < b / a < 4.5


def test_divided_differences_match_uniform_third_differences():
    rng = np.random.default_rng(0)
    Q = rng.normal(size=(12, 3))
    t = np.arange(12) * 0.01
    assert jerk_norms(t, Q).max() == pytest.approx(max_jerk(t, Q), rel=1e-9)
    # exact on a cubic with uneven times
    t = np.cumsum(rng.uniform(0.05, 0.2, 9))
    Q = np.c_[2 * t**3 - t, -0.5 * t**3]
    assert jerk_norms(t, Q) == pytest.approx(np.full(6, np.hypot(12.0, 3.0)))


def test_subdivide_keeps_vertices_and_time():
    P = kinked()
    S = subdivide(P, 16, 1.0)
    assert len(S) == 16
    assert any(np.allclose(S[i], P[1]) for i in range(16))
    assert vmax_times(S, 1.0)[-1] == pytest.approx(vmax_times(P, 1.0)[-1])
    straight = paper_measure(np.array([[0.0, 0.0], [1.0, 2.0]]), 1.0, 16)
    assert straight.max_jerk == pytest.approx(0.0, abs=1e-9) and straight.points == 16


def test_bad_input():
    with pytest.raises(ValueError, match="vmax"):
        vmax_times(smooth(4), [1.0, 0.0])
    with pytest.raises(ValueError, match="n_points"):
        paper_measure(smooth(4), 1.0, 1)
    with pytest.raises(ValueError, match="increasing"):
        jerk_norms(np.zeros(5), np.zeros((5, 2)))


def test_compiled_measure_equals_its_definition():
    """`paper_measure` (compiled) is `subdivide`, `vmax_times` and `jerk_norms` composed."""
    rng = np.random.default_rng(3)
    vmax = np.array([3.15, 3.15, 3.15, 3.2, 3.2, 3.2])
    for _ in range(40):
        n = int(rng.integers(2, 20))
        path = np.cumsum(rng.normal(size=(n, 6)) * rng.uniform(0.001, 0.5), axis=0)
        dup = np.flatnonzero(rng.random(n - 1) < 0.15) + 1
        path[dup] = path[dup - 1]  # repeated waypoints
        for grid in (None, 16, 32):
            ref = dedupe_path(path)
            if grid is not None:
                ref = subdivide(ref, grid, vmax)
            t = vmax_times(ref, vmax)
            j = jerk_norms(t, ref)
            m = paper_measure(path, vmax, grid)
            assert m.points == len(ref)
            assert m.exec_time_s == pytest.approx(t[-1], rel=1e-12, abs=1e-15)
            assert m.max_jerk == pytest.approx(j.max() if len(j) else 0.0, rel=1e-9, abs=1e-9)
