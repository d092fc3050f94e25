"""Tests for hap_gym.sequencing.tsp: OR-Tools wrapper, Held-Karp and first-improvement 2-opt."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from hap_gym.sequencing.tsp import (
    AUTO_EXACT_MAX_N,
    HELD_KARP_MAX_N,
    route_cost,
    solve_tsp,
    solve_tsp_exact,
    two_opt,
)


def brute_force(cost: np.ndarray, start: int, end: int | None) -> float:
    """Optimal route cost by enumerating every permutation."""
    n = cost.shape[0]
    closed = end is None
    middle = [v for v in range(n) if v != start and v != end]
    best = np.inf
    for perm in itertools.permutations(middle):
        route = [start, *perm] + ([] if closed else [end])
        best = min(best, route_cost(cost, route, closed=closed))
    return best


def random_instance(n: int, seed: int, symmetric: bool) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if symmetric:
        pts = rng.uniform(0.0, 10.0, (n, 2))
        return np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    return rng.uniform(0.0, 10.0, (n, n))


def random_ends(n: int, seed: int, closed: bool) -> tuple[int, int | None]:
    rng = np.random.default_rng(seed + 1000)
    start = int(rng.integers(n))
    if closed:
        return start, None
    return start, int((start + 1 + rng.integers(n - 1)) % n)


def check_route(route: list[int], n: int, start: int, end: int | None) -> None:
    assert sorted(route) == list(range(n))
    assert route[0] == start
    if end is not None:
        assert route[-1] == end


def scalar_two_opt(cost: np.ndarray, order: list[int], closed: bool) -> list[int]:
    """Literal transcription of the baselines.md loop, used as the reference."""
    t = list(order)
    n = len(t)
    if closed:
        i_range, k_end = range(0, n - 1), n
    else:
        i_range, k_end = range(1, n - 2), n - 1
    improved = True
    while improved:
        improved = False
        for i in i_range:
            for k in range(i + 1, k_end):
                a, b, c, d = t[i - 1], t[i], t[k], t[(k + 1) % n]
                if a == c or b == d:
                    continue
                if cost[a, b] + cost[c, d] > cost[a, c] + cost[b, d]:
                    t[i : k + 1] = t[i : k + 1][::-1]
                    improved = True
                    break
            if improved:
                break
    return t


def has_improving_move(cost: np.ndarray, t: list[int], closed: bool) -> bool:
    n = len(t)
    i_range, k_end = (range(0, n - 1), n) if closed else (range(1, n - 2), n - 1)
    for i in i_range:
        for k in range(i + 1, k_end):
            a, b, c, d = t[i - 1], t[i], t[k], t[(k + 1) % n]
            if a != c and b != d and cost[a, b] + cost[c, d] > cost[a, c] + cost[b, d]:
                return True
    return False


@pytest.mark.parametrize("n", [3, 4, 5, 6, 7, 8])
@pytest.mark.parametrize("closed", [True, False])
@pytest.mark.parametrize("symmetric", [True, False])
def test_exact_matches_brute_force(n: int, closed: bool, symmetric: bool) -> None:
    for seed in range(3):
        cost = random_instance(n, seed, symmetric)
        start, end = random_ends(n, seed, closed)
        route, value = solve_tsp_exact(cost, start, end)
        check_route(route, n, start, end)
        assert value == pytest.approx(route_cost(cost, route, closed=closed), rel=1e-12)
        assert value == pytest.approx(brute_force(cost, start, end), rel=1e-12)


@pytest.mark.parametrize("n", [4, 6, 8])
@pytest.mark.parametrize("closed", [True, False])
def test_ortools_matches_brute_force(n: int, closed: bool) -> None:
    for seed in range(2):
        cost = random_instance(n, seed, symmetric=seed == 0)
        start, end = random_ends(n, seed, closed)
        route, value = solve_tsp(cost, start=start, end=end, method="ortools", time_limit_s=0.05)
        check_route(route, n, start, end)
        assert value == pytest.approx(route_cost(cost, route, closed=closed), rel=1e-12)
        # Integer scaling to ~1e8 per edge can only cost rounding-level optimality.
        assert value == pytest.approx(brute_force(cost, start, end), rel=1e-6)


def test_auto_uses_ortools_for_larger_n_and_beats_identity() -> None:
    cost = random_instance(25, 3, symmetric=True)
    route, value = solve_tsp(cost, start=4, time_limit_s=0.2)
    check_route(route, 25, 4, None)
    polished = two_opt(cost, route, closed=True)
    assert route_cost(cost, polished, closed=True) == pytest.approx(value, rel=1e-6)
    assert value < route_cost(cost, list(range(25)), closed=True)


def test_trivial_sizes() -> None:
    c = np.array([[0.0, 2.0, 9.0], [1.0, 0.0, 6.0], [7.0, 3.0, 0.0]])
    assert solve_tsp(c[:1, :1]) == ([0], 0.0)
    assert solve_tsp(c[:2, :2], start=1) == ([1, 0], 3.0)
    assert solve_tsp(c[:2, :2], start=0, end=1) == ([0, 1], 2.0)
    assert solve_tsp(c, start=0, end=1) == ([0, 2, 1], 12.0)
    route, value = solve_tsp(c, start=0)
    assert (route, value) == ([0, 2, 1], 13.0)
    assert solve_tsp(c, start=2, end=2) == solve_tsp(c, start=2)


def test_infinite_edges_are_avoided() -> None:
    n = 7
    cost = np.full((n, n), np.inf)
    ring = np.random.default_rng(0).permutation(n)
    for a, b in zip(ring, np.roll(ring, -1), strict=True):
        cost[a, b] = 1.0
    for method in ("exact", "ortools"):
        route, value = solve_tsp(cost, start=int(ring[0]), method=method, time_limit_s=0.05)
        assert value == pytest.approx(n)
        assert route == [int(v) for v in ring]


def test_all_infinite_returns_inf_cost() -> None:
    cost = np.full((5, 5), np.inf)
    route, value = solve_tsp(cost)
    check_route(route, 5, 0, None)
    assert value == np.inf


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"cost": np.ones((3, 4))}, "cost"),
        ({"cost": np.ones(3)}, "cost"),
        ({"cost": np.array([[0.0, np.nan], [1.0, 0.0]])}, "NaN"),
        ({"cost": np.array([[0.0, -1.0], [1.0, 0.0]])}, "negative"),
        ({"cost": np.ones((3, 3)), "start": 3}, "start"),
        ({"cost": np.ones((3, 3)), "start": -1}, "start"),
        ({"cost": np.ones((3, 3)), "end": 5}, "end"),
        ({"cost": np.ones((3, 3)), "time_limit_s": 0.0}, "time_limit_s"),
        ({"cost": np.ones((3, 3)), "exact_max_n": HELD_KARP_MAX_N + 1}, "exact_max_n"),
        ({"cost": np.ones((3, 3)), "exact_max_n": 2.5}, "exact_max_n"),
    ],
)
def test_bad_input_raises(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        solve_tsp(**kwargs)


def test_exact_rejects_large_n() -> None:
    with pytest.raises(ValueError, match="cost"):
        solve_tsp_exact(np.ones((HELD_KARP_MAX_N + 1, HELD_KARP_MAX_N + 1)))
    solve_tsp_exact(np.ones((HELD_KARP_MAX_N, HELD_KARP_MAX_N)))


def test_auto_threshold_is_the_callers_exact_max_n() -> None:
    """method="auto" solves up to exact_max_n nodes exactly (default AUTO_EXACT_MAX_N), the rest
    by OR-Tools: on this 12-node instance OR-Tools (with few solutions) misses the optimum."""
    cost = random_instance(12, 5, symmetric=False)
    exact = solve_tsp_exact(cost, start=0)
    assert solve_tsp(cost, exact_max_n=12) == exact
    assert AUTO_EXACT_MAX_N < 12
    default = solve_tsp(cost, time_limit_s=0.05, solution_limit=1)
    assert default == solve_tsp(cost, method="ortools", time_limit_s=0.05, solution_limit=1)
    assert default[1] > exact[1]


def test_solve_tsp_is_deterministic() -> None:
    cost = random_instance(15, 7, symmetric=True)
    runs = {tuple(solve_tsp(cost, start=2, end=9, time_limit_s=0.1)[0]) for _ in range(3)}
    assert len(runs) == 1


@pytest.mark.parametrize("closed", [True, False])
def test_two_opt_matches_scalar_reference(closed: bool) -> None:
    for seed in range(6):
        n = 5 + 7 * seed
        cost = random_instance(n, seed, symmetric=True)
        order = list(np.random.default_rng(seed).permutation(n))
        assert two_opt(cost, order, closed) == scalar_two_opt(cost, order, closed)


@pytest.mark.parametrize("closed", [True, False])
def test_two_opt_improves_to_local_optimum(closed: bool) -> None:
    for seed in range(5):
        n = 12 + 3 * seed
        cost = random_instance(n, seed, symmetric=True)
        order = [int(v) for v in np.random.default_rng(seed).permutation(n)]
        result = two_opt(cost, order, closed)
        assert sorted(result) == list(range(n))
        assert route_cost(cost, result, closed=closed) <= route_cost(cost, order, closed=closed)
        assert not has_improving_move(cost, result, closed)
        if not closed:
            assert (result[0], result[-1]) == (order[0], order[-1])


def test_two_opt_untangles_a_crossing() -> None:
    pts = np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
    cost = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    result = two_opt(cost, [0, 1, 2, 3], closed=True)
    assert route_cost(cost, result, closed=True) == pytest.approx(4.0)
    assert two_opt(cost, [0, 1, 2, 3], closed=False) == [0, 2, 1, 3]


def test_two_opt_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="symmetric"):
        two_opt(np.array([[0.0, 1.0, 2.0], [5.0, 0.0, 1.0], [2.0, 1.0, 0.0]]), [0, 1, 2], True)
    with pytest.raises(ValueError, match="order"):
        two_opt(np.ones((3, 3)), [0, 1, 1], True)
    with pytest.raises(ValueError, match="inf"):
        two_opt(np.full((3, 3), np.inf), [0, 1, 2], True)


def test_ortools_budget_too_small_for_a_first_solution_still_gives_a_route():
    """A wall-clock limit that ends before the first solution (seen under load with HAP's 10 ms)
    falls back to the cheapest-arc route instead of failing."""
    rng = np.random.default_rng(3)
    pts = rng.uniform(size=(60, 2))
    cost = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    route, c = solve_tsp(cost, start=0, time_limit_s=1e-6, method="ortools")
    assert sorted(route) == list(range(60)) and route[0] == 0
    assert np.isfinite(c)
