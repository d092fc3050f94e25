"""`hap-gym bench fidelity`: does fast mode rank and score agents as full mode does?

Every agent runs the same episodes (seeds seed .. seed + episodes - 1) in both motion modes. Per
agent and mode: mean return, success rate, execution time per task, env steps per second (the
env's own step time: the agents' decisions are the same in both modes). Across agents: the
Spearman rank correlation of the mean returns, the largest relative gaps of return and execution
time per task, the largest success gap (in points), and the speed-up of fast mode (full mode's
mean env step time over fast mode's). Segment by segment, while both modes take the same actions
(a deterministic agent does until an outcome differs), the share of segments whose success
agrees. The episodes run through `runner.run_episode`, whose step times are the env's own.
"""

from __future__ import annotations

from typing import Any

MODES = ("fast", "full")


def _mode_summary(records: list) -> dict[str, Any]:
    """`runner.summarize`'s figures of one mode, with the env's own steps per second."""
    from hap_gym.runner import summarize

    s = summarize(records)
    steps = sum(r.steps for r in records)
    wall = sum(sum(r.step_times_s) for r in records)
    return {
        "mean_return": s["mean_return"],
        "success_rate": s["success_rate"],
        "exec_time_per_task_s": s["exec_time_per_task_s"],
        "steps_per_s": steps / wall if wall > 0 else None,
        "max_jerk_mean": s["max_jerk_mean"],
        "failed_segments": s["failed_segments"],
        "fallback_segments": s["fallback_segments"],
        "steps": steps,
        "env_step_wall_s": wall,
    }


def _agreement(fast: list, full: list) -> tuple[int, int]:
    """(aligned segments, of which the two modes agree on success). An episode's segments are
    compared in order while both modes move to the same task from the same state: up to the
    first segment whose outcome differs (counted: after it the robot is elsewhere)."""
    aligned = agree = 0
    for a, b in zip(fast, full, strict=True):
        for sa, sb in zip(a.segments, b.segments, strict=False):
            if (sa["task"], sa["base"], sa["seeded"]) != (sb["task"], sb["base"], sb["seeded"]):
                break
            aligned += 1
            if sa["success"] != sb["success"]:
                break
            agree += 1
    return aligned, agree


def _rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b) if b else (0.0 if a == b else float("inf"))


def bench_fidelity(
    env_name: str,
    agents: list[str],
    episodes: int,
    tasks: int,
    seed: int,
    progress: bool = True,
) -> dict[str, Any]:
    """Every agent in both modes on the same episodes (module docstring)."""
    from scipy.stats import spearmanr

    import hap_gym
    from hap_gym.agents import make as make_agent
    from hap_gym.motion.pipeline import warm_up
    from hap_gym.runner import run_episodes

    if not agents:
        raise ValueError("--agents: give at least one agent")
    warm_up()
    runs: dict[str, dict[str, list]] = {a: {} for a in agents}
    for mode in MODES:
        env = hap_gym.make_env(env_name, num_tasks=tasks, motion=mode)
        try:
            for name in agents:
                label = f"{mode} {name}" if progress else None
                seeds = range(seed, seed + episodes)
                runs[name][mode] = run_episodes(env, make_agent(name, env), seeds, label)
        finally:
            env.close()
    out: dict[str, Any] = {}
    for name in agents:
        fast, full = runs[name]["fast"], runs[name]["full"]
        aligned, agree = _agreement(fast, full)
        out[name] = {
            "fast": _mode_summary(fast),
            "full": _mode_summary(full),
            "aligned_segments": aligned,
            "segment_success_agreement": agree / aligned if aligned else None,
        }
        f, g = out[name]["fast"], out[name]["full"]
        out[name]["rel_gap_return"] = _rel(f["mean_return"], g["mean_return"])
        out[name]["rel_gap_exec_time"] = _rel(f["exec_time_per_task_s"], g["exec_time_per_task_s"])
        out[name]["success_gap"] = abs(f["success_rate"] - g["success_rate"])
    fast_r = [out[a]["fast"]["mean_return"] for a in agents]
    full_r = [out[a]["full"]["mean_return"] for a in agents]
    rho = float(spearmanr(fast_r, full_r).statistic) if len(agents) > 2 else None
    wall = {m: sum(out[a][m]["env_step_wall_s"] for a in agents) for m in MODES}
    steps = {m: sum(out[a][m]["steps"] for a in agents) for m in MODES}
    per_step = {m: wall[m] / steps[m] for m in MODES}
    return {
        "env": env_name,
        "episodes": episodes,
        "tasks": tasks,
        "seed": seed,
        "agents": out,
        "spearman_return": rho,
        "max_rel_gap_return": max(out[a]["rel_gap_return"] for a in agents),
        "max_rel_gap_exec_time": max(out[a]["rel_gap_exec_time"] for a in agents),
        "max_success_gap": max(out[a]["success_gap"] for a in agents),
        "fast_speedup": per_step["full"] / per_step["fast"],
        "step_s_fast": per_step["fast"],
        "step_s_full": per_step["full"],
    }
