"""Benchmarks printed as JSON by `hap-gym bench ...` (figures are measured, never assumed)."""

from __future__ import annotations

import ctypes
import functools
import time
from collections.abc import Callable

import numpy as np

from hap_gym.config.spec import load_env_spec
from hap_gym.kinematics.robot import rotation_angle
from hap_gym.scene.reach import valid_ik
from hap_gym.scene.taskspace import grid_poses
from hap_gym.scene.world import World


def machine_reference(repeats: int = 3) -> float:
    """Seconds for a fixed single-core workload (a 2M-step pure-Python loop and 20 products of
    200x200 matrices), best of `repeats`. Printed with every benchmark so that runs on machines
    (or on one shared machine at different moments, whose speed can drift by 2-3x) can be
    compared."""
    a = np.random.default_rng(0).random((200, 200))
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        s = 0
        for i in range(2_000_000):
            s += i
        for _ in range(20):
            a @ a
        best = min(best, time.perf_counter() - t0)
    return best


def _at_least(name: str, value: int, low: int = 1) -> None:
    """Benchmark arguments are counts (or seeds, low 0): a bad one fails before any work."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")


def bench_kinematics(env: str, checks: int = 20000, seed: int = 0) -> dict:
    """All-solution IK over the grid, FK cross-checks and collision-check rate."""
    _at_least("checks", checks)
    _at_least("seed", seed, 0)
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


SEQUENCE_METHODS = ("hap", "robotsp", "cluster-rtsp", "greedy")


def bench_sequence(
    env: str,
    tasks: list[int],
    trials: int,
    seed: int = 0,
    methods: tuple[str, ...] = SEQUENCE_METHODS,
) -> dict:
    """Sequencing time (online IK included) and seed-path tour cost of each method on random task
    sets with unknown objects. With several task counts, `by_tasks` shows how time grows."""
    from hap_gym.agents.planners import make_sequencer
    from hap_gym.envs.bookshelf import BookshelfEnv
    from hap_gym.hap.offline import run_decomposition
    from hap_gym.scene.taskspace import sample_objects, sample_tasks

    _at_least("trials", trials)
    _at_least("seed", seed, 0)
    spec = load_env_spec(env)
    if not tasks:
        raise ValueError("tasks must list at least one task count")
    for M in tasks:
        _at_least("tasks", M)
        if M > spec.tasks.max_tasks:
            raise ValueError(
                f"tasks must be in 1..{spec.tasks.max_tasks} (tasks.max_tasks of {spec.source}), "
                f"got {M}"
            )
    dec, _ = run_decomposition(spec)
    seqs = {m: make_sequencer(m, dec) for m in methods}
    rows: dict[str, dict[int, list[dict]]] = {m: {M: [] for M in tasks} for m in methods}
    with BookshelfEnv(spec, num_tasks=max(tasks), decomposition=dec) as bookshelf:
        q_home = bookshelf.q_home
        for M in tasks:
            for trial in range(trials):
                rng = np.random.default_rng([seed, M, trial])
                objects = sample_objects(spec, rng)
                poses = sample_tasks(spec, M, rng)
                _, info = bookshelf.reset(
                    options={"poses": poses, "objects": objects, "num_tasks": M}
                )
                prob, _ = bookshelf.problem()  # the reachable tasks, the env's online IK timed
                for m, seq in seqs.items():
                    plan = seq.plan(prob)
                    rows[m][M].append(
                        {
                            "sequencing_time_s": plan.sequencing_time_s,
                            "planning_time_s": plan.planning_time_s,
                            "ik_time_s": plan.ik_time_s,
                            "tour_cost": plan.tour_cost(q_home),
                            "unreachable": len(info["unreachable_tasks"]) + len(plan.unreachable),
                            "subspaces_used": plan.subspaces_used,
                        }
                    )

    def summary(rs: list[dict]) -> dict:
        def med(k):
            return float(np.median([r[k] for r in rs]))

        return {
            "sequencing_time_median_s": med("sequencing_time_s"),
            "sequencing_time_p95_s": float(np.percentile([r["sequencing_time_s"] for r in rs], 95)),
            "planning_time_median_s": med("planning_time_s"),
            "ik_time_median_s": med("ik_time_s"),
            "tour_cost_median": med("tour_cost"),
            "unreachable_tasks": int(sum(r["unreachable"] for r in rs)),
            "subspaces_used_mean": float(np.mean([r["subspaces_used"] for r in rs])),
            "trials": len(rs),
        }

    out: dict = {"env": spec.name, "tasks": tasks, "trials": trials, "seed": seed, "methods": {}}
    for m in methods:
        allrows = [r for M in tasks for r in rows[m][M]]
        entry = summary(allrows)
        if len(tasks) > 1:
            entry["by_tasks"] = {str(M): summary(rows[m][M]) for M in tasks}
        out["methods"][m] = entry
    return out


def bench_motion(
    env: str,
    pairs: int,
    seed: int = 0,
    seed_kind: str = "straight",
    mode: str = "full",
    goals: str = "reachable",
) -> dict:
    """Plan `pairs` segments between consecutive random tasks (with unknown objects).

    Goals are the HAP-matched configurations of the tasks (the candidate closest to the previous
    goal when a task matches no subspace), so both seed kinds plan the same moves: `straight`
    seeds with the straight line, `roadmap` with the subspace roadmap path where both ends share
    a subspace (straight otherwise).

    `goals="reachable"` asks only solvable queries, as motion-planning benchmarks do: a goal
    counts once a compiled RRT-Connect with a large budget (`REACHABILITY_SAMPLES`, the full
    joint box, its own seeded generator) reaches it from home in the episode's scene, so every
    planned pair is connected through home. A goal that fails that test is replaced by the
    task's next candidate (nearest the previous goal first), and a task with no such candidate
    is skipped; both are counted in the output. `goals="any"` plans to every valid IK solution
    chosen as above, reachable or not.
    """
    from hap_gym.config.agents import load_agent_config
    from hap_gym.envs.bookshelf import BookshelfEnv
    from hap_gym.hap.offline import REACHABILITY_SAMPLES, run_decomposition
    from hap_gym.hap.subspaces import Subspaces
    from hap_gym.motion.pipeline import SegmentPlanner, warm_up
    from hap_gym.motion.rrt import plan_rrt_connect
    from hap_gym.scene.taskspace import sample_objects, sample_tasks

    if seed_kind not in ("straight", "roadmap"):
        raise ValueError(f"--seed-kind must be straight or roadmap, got {seed_kind!r}")
    if goals not in ("reachable", "any"):
        raise ValueError(f"--goals must be reachable or any, got {goals!r}")
    if mode not in ("full", "fast"):
        raise ValueError(f"--mode must be full or fast, got {mode!r}")
    _at_least("pairs", pairs)
    _at_least("seed", seed, 0)
    spec = load_env_spec(env)
    dec, _ = run_decomposition(spec)
    hap = Subspaces.of(dec, load_agent_config("hap").online)  # HAP's matching of the goals
    warm_up()
    rng = np.random.default_rng(seed)
    results, seeded = [], 0
    tally = {"tested": 0, "unreachable": 0, "replaced": 0, "skipped": 0}

    def reachable(world: World, q: np.ndarray) -> bool:
        if goals == "any":
            return True
        r = plan_rrt_connect(
            world.fast_checker,
            dec.home,
            q,
            np.random.default_rng([seed, tally["tested"]]),
            max_samples=REACHABILITY_SAMPLES,
            shortcut=False,
        )
        tally["tested"] += 1
        tally["unreachable"] += not r.success
        return r.success

    def goal(world: World, first: np.ndarray | None, c: np.ndarray, near: np.ndarray | None):
        order = c if near is None else c[np.argsort(np.linalg.norm(c - near, axis=1))]
        if first is not None:
            order = np.vstack([first, order])
        for i, q in enumerate(order):
            if reachable(world, q):
                tally["replaced"] += i > 0
                return q, first is not None and i == 0
        tally["skipped"] += 1
        return None, False

    with BookshelfEnv(spec, num_tasks=12, decomposition=dec) as bookshelf:
        world = bookshelf.world
        planner = SegmentPlanner(world, spec.motion, mode)
        base = spec.base.home_index
        while len(results) < pairs:
            objects = sample_objects(spec, rng)
            poses = sample_tasks(spec, 12, rng)
            bookshelf.reset(options={"poses": poses, "objects": objects})
            prob, _ = bookshelf.problem()  # the reachable tasks, in order
            cands = prob.candidates
            sub, node, q_star = hap.match(prob)
            prev = None
            for t in range(prob.n_tasks):
                c = cands[base][t]
                if len(c) == 0 or (sub[t] >= 0 and int(dec.base_index[sub[t]]) != base):
                    continue
                matched = q_star[t] if sub[t] >= 0 else None
                q, on_roadmap = goal(world, matched, c, None if prev is None else prev[1])
                if q is None:
                    continue
                if prev is None:
                    prev = (t, q, on_roadmap)
                    continue
                pt, pq, prev_on_roadmap = prev
                path = None
                if seed_kind == "roadmap" and on_roadmap and prev_on_roadmap and sub[t] == sub[pt]:
                    nodes = dec.path(int(sub[t]), int(node[pt]), int(node[t]))
                    path = np.vstack([pq, dec.configs[sub[t], nodes], q])
                    seeded += 1
                r = planner.plan(pq, q, path, int(rng.integers(2**31)))
                results.append(r)
                prev = (t, q, on_roadmap) if r.success else prev
                if len(results) >= pairs:
                    break
    ok = [r for r in results if r.success]
    pt = np.array([r.planning_time_s for r in results])
    return {
        "env": spec.name,
        "mode": mode,
        "seed_kind": seed_kind,
        "segments": len(results),
        "roadmap_seeded_segments": seeded,
        "success_rate": len(ok) / len(results),
        "optimizer_success_rate": float(np.mean([r.optimizer_success for r in results])),
        "fallback_rate": float(np.mean([r.fallback_used for r in results])),
        "planning_time_median_s": float(np.median(pt)),
        "planning_time_p95_s": float(np.percentile(pt, 95)),
        "exec_time_median_s": float(np.median([r.exec_time_s for r in ok])) if ok else None,
        "max_jerk_median": float(np.median([r.max_jerk for r in ok])) if ok else None,
        "path_length_median": float(np.median([r.path_length for r in ok])) if ok else None,
        "all_trajectories_validated": all(r.validated for r in ok),
        "sample_rate_hz": spec.motion.sample_rate,
        "failure_reasons": _count([r.failure_reason for r in results if not r.success]),
        "goals": goals,
        "goals_tested_for_reachability": tally["tested"],
        "goals_unreachable_from_home": tally["unreachable"],
        "goals_replaced_by_another_candidate": tally["replaced"],
        "tasks_skipped_no_reachable_candidate": tally["skipped"],
    }


def _count(items: list) -> dict:
    out: dict = {}
    for i in items:
        out[str(i)] = out.get(str(i), 0) + 1
    return out


def bench_step(
    env: str,
    episodes: int = 3,
    tasks: int | None = None,
    seed: int = 0,
    agent_name: str = "hap",
) -> dict:
    """Reset time, fast-mode steps per second and full-mode median step time, acting with
    `agent_name` (its seeds decide how often fast mode needs its fallback); `tasks` None: the
    env's `tasks.default_tasks`."""

    import hap_gym
    from hap_gym.agents import make as make_agent
    from hap_gym.motion.pipeline import warm_up
    from hap_gym.runner import run_episode, summarize

    if tasks is None:
        tasks = load_env_spec(env).tasks.default_tasks
    _at_least("episodes", episodes)
    _at_least("tasks", tasks)
    _at_least("seed", seed, 0)
    warm_up()
    out: dict = {
        "env": env,
        "agent": agent_name,
        "episodes": episodes,
        "tasks": tasks,
        "seed": seed,
    }
    for mode in ("fast", "full"):
        e = hap_gym.make_env(env, num_tasks=tasks, motion=mode)
        agent = make_agent(agent_name, e)
        records = [run_episode(e, agent, seed + ep) for ep in range(episodes)]
        e.close()
        resets = [r.reset_time_s for r in records]
        steps = [t for r in records for t in r.step_times_s]
        ok = summarize(records)["segment_success_rate"]
        if mode == "fast":
            out.update(
                reset_s=float(np.median(resets)),
                steps_per_s_fast=len(steps) / sum(steps),
                step_s_median_fast=float(np.median(steps)),
                segment_success_fast=ok,
            )
        else:
            out.update(
                step_s_median_full=float(np.median(steps)),
                step_s_p95_full=float(np.percentile(steps, 95)),
                segment_success_full=ok,
            )
    return out


def _rss_mb() -> float:
    """This process's resident set size in MB (Linux: /proc/self/statm; no dependency)."""
    import os

    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


class _MallInfo2(ctypes.Structure):
    _fields_ = [
        (name, ctypes.c_size_t)
        for name in (
            "arena", "ordblks", "smblks", "hblks", "hblkhd",
            "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost",
        )
    ]  # fmt: skip


@functools.cache
def _mallinfo2() -> Callable[[], _MallInfo2] | None:
    """glibc's `mallinfo2` (2.33+), or None where the C library has none."""
    try:
        fn = ctypes.CDLL(None).mallinfo2
    except (OSError, AttributeError, TypeError):  # no such symbol; no dlopen(NULL) (Windows)
        return None
    fn.restype = _MallInfo2
    return fn


def _heap_in_use_mb() -> float | None:
    """MB the C allocator has handed out and not got back (all arenas, mmapped chunks too):
    unlike RSS, blind to memory freed earlier in the process and reused, so a native leak
    shows even after other work freed more than it leaks. None without glibc."""
    fn = _mallinfo2()
    if fn is None:
        return None
    m = fn()
    return (m.uordblks + m.hblkhd) / 2**20


def theil_sen_slope(x: np.ndarray, y: np.ndarray, max_points: int = 400) -> float:
    """The median of the slopes between all pairs of points (Theil-Sen): a linear trend that
    one allocation burst (a step in y) or a few outliers do not move, unlike least squares.
    Long series are thinned to `max_points` evenly spaced points first (pairs grow as n²)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if len(x) < 2:
        return 0.0
    if len(x) > max_points:
        keep = np.unique(np.linspace(0, len(x) - 1, max_points).round().astype(int))
        x, y = x[keep], y[keep]
    i, j = np.triu_indices(len(x), k=1)
    dx = x[j] - x[i]
    ok = dx != 0
    return float(np.median((y[j] - y[i])[ok] / dx[ok]))


def bench_soak(env: str, episodes: int = 1000, tasks: int = 10, seed: int = 0) -> dict:
    """Random valid actions (`env.action_space.sample()`, which draws from the masks the env
    sets after every step) in fast mode for `episodes` episodes of `tasks` tasks: what grows
    and what breaks over a long run.

    Resident memory is sampled after every episode. `rss_growth_kb_per_episode` is the
    least-squares slope of the samples after a warm-up (the first tenth of the episodes, at
    least 5, where allocator pools and caches fill): fitted to every sample, a one-time burst
    of B KB moves it by at most 1.5 B / n (not by B, as an end-minus-start difference would),
    and a periodic pattern (the world rebuilds its PyBullet scene every few dozen resets to
    free shapes) averages out. `rss_growth_kb_per_episode_theil_sen`, the median of pairwise
    slopes, ignores a burst altogether but reads part of a sawtooth's rise in short runs.
    `heap_growth_kb_per_episode` is the same fit to the C heap in use (glibc's `mallinfo2`;
    None elsewhere), which memory freed earlier in the process cannot hide, as it hides an RSS
    rise (a run after another in one process reads flat RSS until it passes the first's peak).
    An exception in an episode counts in `crashes` (the first one's text is kept) and the run
    goes on with the next episode. A terminated episode must end with no pending task
    (`episodes_terminated_with_pending` counts those that did not: an env fault); a truncated
    one may (`episodes_truncated`, `episodes_truncated_with_pending`: random actions can go
    home from home until the step limit, 3 x max_tasks + 5). `pending_tasks_at_end` sums the
    pending tasks at the episodes' ends, `tasks_lost` the tasks that ended neither done,
    failed nor pending."""
    import gc

    import hap_gym
    from hap_gym.motion.pipeline import warm_up
    from hap_gym.sequencing.problem import DONE, FAILED, PENDING

    _at_least("episodes", episodes)
    _at_least("tasks", tasks)
    _at_least("seed", seed, 0)
    warm_up()
    e = hap_gym.make_env(env, num_tasks=tasks, motion="fast")
    world = e.unwrapped.world
    e.action_space.seed(seed)
    warmup = min(episodes - 1, max(5, episodes // 10))
    rss: list[float] = []
    heap: list[float | None] = []
    crashes, first_error = 0, None
    steps = truncated = trunc_pending = term_pending = pending_total = 0
    lost = done_total = failed_total = 0
    bodies_start = None
    bodies_max = 0
    objects_start = None
    t0 = time.perf_counter()
    for ep in range(episodes):
        try:
            _, info = e.reset(seed=seed + ep)
            if bodies_start is None:
                bodies_start = world.client.getNumBodies()
            over = False
            while not over:
                _, _, term, trunc, info = e.step(e.action_space.sample())
                steps += 1
                over = term or trunc
            status = np.asarray(info["task_status"])
            pending = int((status == PENDING).sum())
            n_done, n_failed = int((status == DONE).sum()), int((status == FAILED).sum())
            truncated += bool(trunc)
            trunc_pending += bool(trunc) and pending > 0
            term_pending += bool(term) and pending > 0
            pending_total += pending
            lost += tasks - pending - n_done - n_failed
            done_total += n_done
            failed_total += n_failed
        except Exception as exc:  # a soak counts crashes and goes on
            crashes += 1
            if first_error is None:
                first_error = f"episode {ep}: {type(exc).__name__}: {exc}"
        rss.append(_rss_mb())
        heap.append(_heap_in_use_mb())
        bodies_max = max(bodies_max, world.client.getNumBodies())
        if ep == warmup:
            objects_start = len(gc.get_objects())
    elapsed = time.perf_counter() - t0
    bodies_end = world.client.getNumBodies()
    objects_end = len(gc.get_objects())
    e.close()
    x = np.arange(warmup, episodes)
    y = np.asarray(rss[warmup:]) * 1024.0  # KB
    lsq = float(np.polyfit(x, y, 1)[0]) if len(x) >= 2 else 0.0
    heap_growth = None
    if heap[0] is not None:
        h = np.asarray(heap[warmup:], dtype=float) * 1024.0
        heap_growth = float(np.polyfit(x, h, 1)[0]) if len(x) >= 2 else 0.0
    return {
        "env": env,
        "episodes": episodes,
        "tasks": tasks,
        "seed": seed,
        "motion": "fast",
        "warmup_episodes": warmup,
        "rss_start_mb": rss[0],
        "rss_after_warmup_mb": rss[warmup],
        "rss_end_mb": rss[-1],
        "rss_max_mb": max(rss),
        "rss_growth_kb_per_episode": lsq,
        "rss_growth_kb_per_episode_theil_sen": theil_sen_slope(x, y),
        "heap_start_mb": heap[0],
        "heap_end_mb": heap[-1],
        "heap_growth_kb_per_episode": heap_growth,
        "bodies_start": bodies_start,
        "bodies_end": bodies_end,
        "bodies_max": bodies_max,
        "python_objects_after_warmup": objects_start,
        "python_objects_end": objects_end,
        "crashes": crashes,
        "first_error": first_error,
        "steps": steps,
        "episodes_per_s": episodes / elapsed,
        "steps_per_s": steps / elapsed,
        "episodes_truncated": truncated,
        "episodes_truncated_with_pending": trunc_pending,
        "episodes_terminated_with_pending": term_pending,
        "pending_tasks_at_end": pending_total,
        "tasks_lost": lost,
        "tasks_done": done_total,
        "tasks_failed": failed_total,
    }
