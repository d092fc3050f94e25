"""Travelling-salesman solvers used by online task sequencing and by the baselines.

Three solvers share one cost convention (``cost[i, j]`` is the cost of travelling from node ``i``
to node ``j``; the diagonal is ignored):

* :func:`solve_tsp` -- OR-Tools routing (PATH_CHEAPEST_ARC + GUIDED_LOCAL_SEARCH), the solver the
  HAP paper uses for its per-subspace TSPs (Alg. 5, line 6); small instances are solved exactly.
* :func:`solve_tsp_exact` -- Held-Karp dynamic programming, exact for small ``n``.
* :func:`two_opt` -- first-improvement 2-opt exactly as the RoboTSP / Cluster-RTSP originals run it.

A route is a list of node indices. A *closed* tour starts at ``start`` and does not repeat it; its
cost includes the edge back to ``start``. An *open* path runs from ``start`` to ``end`` inclusive.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

__all__ = [
    "AUTO_EXACT_MAX_N",
    "HELD_KARP_MAX_N",
    "route_cost",
    "solve_tsp",
    "solve_tsp_exact",
    "two_opt",
]

HELD_KARP_MAX_N = 13
"""Largest ``n`` :func:`solve_tsp_exact` accepts: Held-Karp keeps ``2**(n-1) * (n-1)`` states and
their predecessors, and its time grows like ``2**n * n**2`` (a hard limit, not a policy)."""

AUTO_EXACT_MAX_N = 9
"""Default policy of ``solve_tsp(method="auto")``: instances of up to this many nodes are solved
exactly, larger ones by OR-Tools. Callers with a time budget of their own pass ``exact_max_n``
(at most :data:`HELD_KARP_MAX_N`)."""

_ORTOOLS_EDGE_SCALE = 1e8


def _validate_cost(cost: np.ndarray, *, allow_inf: bool) -> np.ndarray:
    """Return ``cost`` as a float64 copy with zeroed diagonal; raise ValueError naming ``cost``."""
    try:
        c = np.array(cost, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"cost must be a numeric (n, n) array: {exc}") from exc
    if c.ndim != 2 or c.shape[0] != c.shape[1]:
        raise ValueError(f"cost must be a square (n, n) array, got shape {c.shape}")
    if c.shape[0] == 0:
        raise ValueError("cost must have at least one node, got shape (0, 0)")
    np.fill_diagonal(c, 0.0)
    if np.isnan(c).any():
        raise ValueError("cost contains NaN")
    if (c < 0).any():
        raise ValueError("cost contains negative entries")
    if not allow_inf and np.isinf(c).any():
        raise ValueError("cost contains inf; this routine needs finite costs")
    return c


def _validate_node(value: int | None, n: int, name: str) -> int | None:
    """Check that ``value`` is None or an integer node index in ``[0, n)``."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an int node index, got {value!r}")
    if not 0 <= int(value) < n:
        raise ValueError(f"{name}={value} is out of range for {n} nodes")
    return int(value)


def _validate_order(order: list[int] | np.ndarray, n: int) -> np.ndarray:
    """Check that ``order`` is a permutation of ``range(n)``."""
    o = np.asarray(order)
    if o.ndim != 1 or o.shape[0] != n or not np.issubdtype(o.dtype, np.integer):
        raise ValueError(f"order must be a 1-D integer permutation of range({n}), got {order!r}")
    if not np.array_equal(np.sort(o), np.arange(n)):
        raise ValueError(f"order must be a permutation of range({n}), got {order!r}")
    return o.astype(np.intp, copy=True)


def _with_inf_penalty(c: np.ndarray) -> np.ndarray:
    """Replace inf by a penalty larger than any route of finite edges.

    Minimising the penalised matrix therefore first minimises the number of infinite edges used,
    then the finite cost; the true (possibly infinite) cost is recomputed afterwards.
    """
    inf = np.isinf(c)
    if not inf.any():
        return c
    finite_max = float(c[~inf].max()) if (~inf).any() else 0.0
    penalty = (c.shape[0] + 1) * max(finite_max, 1.0)
    return np.where(inf, penalty, c)


def route_cost(cost: np.ndarray, route: list[int] | np.ndarray, *, closed: bool) -> float:
    """Float cost of ``route`` under ``cost``; ``closed`` adds the edge back to ``route[0]``."""
    c = np.asarray(cost, dtype=np.float64)
    r = np.asarray(route, dtype=np.intp)
    if r.size <= 1:
        return 0.0
    total = float(c[r[:-1], r[1:]].sum())
    if closed:
        total += float(c[r[-1], r[0]])
    return total


def _trivial_route(n: int, start: int) -> list[int] | None:
    """Route for ``n <= 2``, where there is nothing to optimise, else None."""
    if n == 1:
        return [start]
    if n == 2:
        return [start, 1 - start]
    return None


def solve_tsp_exact(
    cost: np.ndarray, start: int = 0, end: int | None = None
) -> tuple[list[int], float]:
    """Exact TSP by Held-Karp dynamic programming, for ``n <= HELD_KARP_MAX_N``.

    ``end=None`` (or ``end == start``) gives the best closed tour from ``start``; otherwise the best
    Hamiltonian path from ``start`` to ``end``. Ties go to the lexicographically-first predecessor,
    so the result is deterministic. Returns the route and its float cost.
    """
    c = _validate_cost(cost, allow_inf=True)
    n = c.shape[0]
    start = _validate_node(start, n, "start")
    assert start is not None
    end = _validate_node(end, n, "end")
    closed = end is None or end == start
    if n > HELD_KARP_MAX_N:
        raise ValueError(f"cost has n={n} nodes; solve_tsp_exact supports n <= {HELD_KARP_MAX_N}")
    trivial = _trivial_route(n, start)
    if trivial is not None:
        return trivial, route_cost(c, trivial, closed=closed)
    route = _held_karp(_with_inf_penalty(c), start, None if closed else end)
    return route, route_cost(c, route, closed=closed)


def _held_karp(c: np.ndarray, start: int, end: int | None) -> list[int]:
    """Held-Karp over the nodes other than ``start``, vectorised one subset size at a time."""
    n = c.shape[0]
    others = np.array([v for v in range(n) if v != start], dtype=np.intp)
    m = others.size
    sub = c[np.ix_(others, others)]  # sub[i, j]: cost from others[i] to others[j]
    n_masks = 1 << m
    dp = np.full((n_masks, m), np.inf)
    parent = np.full((n_masks, m), -1, dtype=np.intp)
    bits = (1 << np.arange(m)).astype(np.int64)
    dp[bits, np.arange(m)] = c[start, others]
    masks = np.arange(n_masks, dtype=np.int64)
    popcount = np.array([bin(int(x)).count("1") for x in masks])
    # Transition into ``j`` comes from a subset without ``j`` ending at ``i``.
    sub_t = sub.T[None, :, :]  # [., j, i] = cost i -> j
    for size in range(2, m + 1):
        layer = masks[popcount == size]
        prev = layer[:, None] ^ bits[None, :]  # (L, j): mask with j removed
        cand = dp[prev] + sub_t  # (L, j, i)
        best_i = np.argmin(cand, axis=2)
        best = np.take_along_axis(cand, best_i[:, :, None], axis=2)[:, :, 0]
        in_mask = (layer[:, None] & bits[None, :]) != 0
        dp[layer] = np.where(in_mask, best, np.inf)
        parent[layer] = np.where(in_mask, best_i, -1)
    full = n_masks - 1
    if end is None:
        last = int(np.argmin(dp[full] + c[others, start]))
    else:
        last = int(np.flatnonzero(others == end)[0])
    path: list[int] = []
    mask = full
    for _ in range(m):
        path.append(int(others[last]))
        prev_last = int(parent[mask, last])
        mask ^= 1 << last
        last = prev_last
    return [start, *reversed(path)]


def solve_tsp(
    cost: np.ndarray,
    *,
    start: int = 0,
    end: int | None = None,
    time_limit_s: float = 1.0,
    method: Literal["auto", "ortools", "exact"] = "auto",
    exact_max_n: int = AUTO_EXACT_MAX_N,
    solution_limit: int | None = None,
) -> tuple[list[int], float]:
    """Solve a TSP over ``cost`` and return ``(route, float cost)``.

    ``end=None`` (or ``end == start``): closed tour from depot ``start``, returned starting at
    ``start`` without repeating it. ``end=j``: open path with fixed ends ``start .. j``.

    ``method="auto"`` solves ``n <= exact_max_n`` (default :data:`AUTO_EXACT_MAX_N`, at most
    :data:`HELD_KARP_MAX_N`) exactly (Held-Karp) and larger instances with OR-Tools routing
    (PATH_CHEAPEST_ARC first solution, GUIDED_LOCAL_SEARCH until ``time_limit_s``).
    Infinite costs are replaced by a penalty larger than any finite route, so a route avoiding them
    is found whenever the solver can; the returned cost is recomputed from the float matrix and is
    then finite, or inf if no such route was found.

    If the time limit runs out before OR-Tools' first solution, the first solution (cheapest arc)
    is returned, found without a time limit.

    Determinism: the exact path and OR-Tools' move sequence are deterministic (OR-Tools routing
    has no random seed). GLS stops on the wall-clock limit, so on a loaded machine it may stop at
    a different iteration; pass ``solution_limit`` to also bound the number of search solutions
    for strict reproducibility.
    """
    c = _validate_cost(cost, allow_inf=True)
    n = c.shape[0]
    start = _validate_node(start, n, "start")
    assert start is not None
    end = _validate_node(end, n, "end")
    if not (np.isfinite(time_limit_s) and time_limit_s > 0):
        raise ValueError(f"time_limit_s must be a positive finite number, got {time_limit_s!r}")
    if method not in ("auto", "ortools", "exact"):
        raise ValueError(f"method must be 'auto', 'ortools' or 'exact', got {method!r}")
    if solution_limit is not None and solution_limit <= 0:
        raise ValueError(f"solution_limit must be positive, got {solution_limit!r}")
    if (
        isinstance(exact_max_n, bool)
        or not isinstance(exact_max_n, (int, np.integer))
        or not 0 <= exact_max_n <= HELD_KARP_MAX_N
    ):
        raise ValueError(
            f"exact_max_n must be an integer in [0, {HELD_KARP_MAX_N}], got {exact_max_n!r}"
        )
    closed = end is None or end == start
    trivial = _trivial_route(n, start)
    if trivial is not None:
        return trivial, route_cost(c, trivial, closed=closed)
    if n == 3 and not closed:
        middle = 3 - start - end
        route = [start, middle, end]
        return route, route_cost(c, route, closed=False)
    use_exact = method == "exact" or (method == "auto" and n <= exact_max_n)
    if use_exact:
        return solve_tsp_exact(c, start=start, end=None if closed else end)
    route = _solve_ortools(c, start, None if closed else end, time_limit_s, solution_limit)
    return route, route_cost(c, route, closed=closed)


def _integer_costs(c: np.ndarray) -> np.ndarray:
    """Scale costs so the largest finite edge is ~1e8 and inf is a penalty beyond any finite route.

    With ``n`` edges per route, the worst route total is ``n * (n + 1) * 1e8``, far below int64's
    9.2e18 for any ``n`` a routing model can hold.
    """
    n = c.shape[0]
    inf = np.isinf(c)
    finite_max = float(c[~inf].max()) if (~inf).any() else 0.0
    scale = _ORTOOLS_EDGE_SCALE / finite_max if finite_max > 0 else 1.0
    scaled = np.rint(np.where(inf, 0.0, c) * scale).astype(np.int64)
    penalty = np.int64((n + 1) * _ORTOOLS_EDGE_SCALE)
    return np.where(inf, penalty, scaled)


def _solve_ortools(
    c: np.ndarray, start: int, end: int | None, time_limit_s: float, solution_limit: int | None
) -> list[int]:
    """Run OR-Tools routing with one vehicle; ``end=None`` returns to ``start``."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    n = c.shape[0]
    if end is None:
        manager = pywrapcp.RoutingIndexManager(n, 1, start)
    else:
        manager = pywrapcp.RoutingIndexManager(n, 1, [start], [end])
    routing = pywrapcp.RoutingModel(manager)
    transit = routing.RegisterTransitMatrix(_integer_costs(c).tolist())
    routing.SetArcCostEvaluatorOfAllVehicles(transit)
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = (
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    )
    params.time_limit.FromMicroseconds(max(1, int(round(time_limit_s * 1e6))))
    if solution_limit is not None:
        params.solution_limit = int(solution_limit)
    solution = routing.SolveWithParameters(params)
    if solution is None:
        # the wall clock ran out before the first solution (a loaded machine, a tiny budget):
        # PATH_CHEAPEST_ARC alone always completes on a full matrix, so take its route
        params = pywrapcp.DefaultRoutingSearchParameters()
        params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
        params.solution_limit = 1
        solution = routing.SolveWithParameters(params)
    if solution is None:
        raise RuntimeError(f"OR-Tools found no route (status {routing.status()})")
    route: list[int] = []
    index = routing.Start(0)
    while not routing.IsEnd(index):
        route.append(manager.IndexToNode(index))
        index = solution.Value(routing.NextVar(index))
    if end is not None:
        route.append(manager.IndexToNode(index))
    return route


def two_opt(cost: np.ndarray, order: list[int] | np.ndarray, closed: bool) -> list[int]:
    """First-improvement 2-opt, exactly as the RoboTSP and Cluster-RTSP originals run it.

    Closed tour: scan ``i = 0..n-2``, ``k = i+1..n-1`` with ``a = t[i-1]`` (wrapping),
    ``b = t[i]``, ``c = t[k]``, ``d = t[(k+1) % n]``; skip if ``a == c`` or ``b == d``; if
    ``w(a,b) + w(c,d) > w(a,c) + w(b,d)`` (strict, no tolerance) reverse ``t[i..k]`` and restart the
    scan. Stop after a scan without change. The first element may move; callers rotate as needed.

    Open path (``closed=False``): the same test with ``i = 1..n-3``, ``k = i+1..n-2``, so
    ``a = t[i-1]`` and ``d = t[k+1]`` always exist and both endpoints stay fixed.

    The scan is vectorised over blocks of ``(i, k)`` pairs but applies the lexicographically first
    improving pair, which is what the scalar loop with restarts does. The exchange test assumes a
    symmetric cost (reversal does not change a segment's cost), so asymmetric matrices are rejected.
    """
    c = _validate_cost(cost, allow_inf=False)
    n = c.shape[0]
    tour = _validate_order(order, n)
    if not np.allclose(c, c.T, rtol=1e-9, atol=1e-12):
        raise ValueError("cost must be symmetric for 2-opt")
    if closed:
        i_lo, i_hi, k_hi = 0, n - 1, n  # i in [0, n-2], k in [i+1, n-1]
    else:
        i_lo, i_hi, k_hi = 1, n - 2, n - 1  # i in [1, n-3], k in [i+1, n-2]
    if i_hi - i_lo < 1 or n < 3:
        return tour.tolist()
    block_rows = max(1, 65536 // n)
    ks = np.arange(k_hi)
    while True:
        move = _first_improving_move(c, tour, i_lo, i_hi, ks, block_rows)
        if move is None:
            return tour.tolist()
        i, k = move
        tour[i : k + 1] = tour[i : k + 1][::-1].copy()


def _first_improving_move(
    c: np.ndarray, tour: np.ndarray, i_lo: int, i_hi: int, ks: np.ndarray, block_rows: int
) -> tuple[int, int] | None:
    """Lexicographically first ``(i, k)`` passing the strict 2-opt exchange test, or None."""
    n = tour.size
    c_node = tour[ks]
    d_node = tour[(ks + 1) % n]
    w_cd = c[c_node, d_node]
    for r0 in range(i_lo, i_hi, block_rows):
        rows = np.arange(r0, min(r0 + block_rows, i_hi))
        a_node = tour[rows - 1]  # index -1 wraps to the last element for closed tours
        b_node = tour[rows]
        lhs = c[a_node, b_node][:, None] + w_cd[None, :]
        rhs = c[a_node[:, None], c_node[None, :]] + c[b_node[:, None], d_node[None, :]]
        valid = (
            (ks[None, :] > rows[:, None])
            & (a_node[:, None] != c_node[None, :])
            & (b_node[:, None] != d_node[None, :])
        )
        better = valid & (lhs > rhs)
        flat = int(np.argmax(better))
        if better.flat[flat]:
            row, k = divmod(flat, ks.size)
            return int(rows[row]), int(k)
    return None
