"""The leaderboard: `bench policies` with the normalised score (0 = random, 100 = HAP)."""

from __future__ import annotations

import numpy as np
import pytest

import hap_gym
from hap_gym.agents import make as make_agent
from hap_gym.runner import run_episode
from hap_gym.training.bench import bench_policies, policies_markdown


def test_normalised_scores_against_independent_runs():
    out = bench_policies("bookshelf-ur5", ["greedy", "hap", "random"], 2, 2, 5, "fast", False)
    env = hap_gym.make_env("bookshelf-ur5", num_tasks=2, motion="fast")
    try:
        ret = {}
        for a in ("greedy", "hap", "random"):
            agent = make_agent(a, env)
            ret[a] = [run_episode(env, agent, 5 + e).episode_return for e in range(2)]
    finally:
        env.close()
    lo, hi = np.mean(ret["random"]), np.mean(ret["hap"])
    g = out["agents"]["greedy"]
    assert g["mean_return"] == pytest.approx(np.mean(ret["greedy"]))
    score = 100 * (np.asarray(ret["greedy"]) - lo) / (hi - lo)
    assert g["normalised_score"] == pytest.approx(score.mean())
    assert g["stderr_normalised_score"] == pytest.approx(score.std() / np.sqrt(2))
    assert g["stderr_return"] == pytest.approx(np.std(ret["greedy"]) / np.sqrt(2))
    assert out["agents"]["hap"]["normalised_score"] == pytest.approx(100.0)
    assert out["agents"]["random"]["normalised_score"] == pytest.approx(0.0)
    md = policies_markdown(out)
    assert f"| greedy | {g['mean_return']:.2f} ± {g['stderr_return']:.2f} |" in md
    assert f"{g['normalised_score']:.1f} ± {g['stderr_normalised_score']:.1f} |" in md


def test_motion_settings_reach_the_benchmarks_env_and_are_recorded():
    slow = {"velocity_limit": 0.5}
    out = bench_policies("bookshelf-ur5", ["greedy"], 1, 2, 7, "fast", False, motion_settings=slow)
    env = hap_gym.make_env("bookshelf-ur5", num_tasks=2, motion="fast", motion_settings=slow)
    try:
        assert env.unwrapped.motion_spec.velocity_limit == 0.5
        alone = run_episode(env, make_agent("greedy", env), 7)
    finally:
        env.close()
    base = bench_policies("bookshelf-ur5", ["greedy"], 1, 2, 7, "fast", False)
    g = out["agents"]["greedy"]
    assert out["motion_settings"] == slow and base["motion_settings"] == {}
    assert g["returns"] == [alone.episode_return]
    # every joint at half a rad/s at most: the same tasks take longer than at the robot's limits
    assert g["exec_time_per_task_s"] > 1.5 * base["agents"]["greedy"]["exec_time_per_task_s"]
    # the table says which settings its figures were made with
    assert "fast mode, velocity_limit=0.5, 1 episodes" in policies_markdown(out)
    assert "fast mode, 1 episodes" in policies_markdown(base)
