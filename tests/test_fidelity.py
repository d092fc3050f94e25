"""`hap-gym bench fidelity`: every agent in both modes on the same episodes. Its figures are
checked against episodes run here independently, and its aggregates against its own rows."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.stats import spearmanr

import hap_gym
from hap_gym.agents import make
from hap_gym.runner import run_episodes, summarize

ENV, TASKS, SEED, EPISODES = "bookshelf-ur5", 2, 11, 2
AGENTS = ["hap", "greedy", "random"]


@pytest.fixture(scope="module")
def result():
    from hap_gym.experiments.fidelity import bench_fidelity

    return bench_fidelity(ENV, AGENTS, EPISODES, TASKS, SEED, progress=False)


def test_each_mode_is_what_the_env_gives_in_that_mode(result):
    """Per agent and mode, the return and success of an independent run of the same seeds."""
    for mode in ("fast", "full"):
        env = hap_gym.make_env(ENV, num_tasks=TASKS, motion=mode)
        try:
            for name in ("hap", "random"):
                s = summarize(run_episodes(env, make(name, env), range(SEED, SEED + EPISODES)))
                got = result["agents"][name][mode]
                assert got["mean_return"] == pytest.approx(s["mean_return"], abs=1e-9)
                assert got["success_rate"] == s["success_rate"]
        finally:
            env.close()


def test_aggregates_follow_from_the_agents_rows(result):
    a = result["agents"]
    fast = [a[n]["fast"]["mean_return"] for n in AGENTS]
    full = [a[n]["full"]["mean_return"] for n in AGENTS]
    assert result["spearman_return"] == pytest.approx(spearmanr(fast, full).statistic)
    gaps = [abs(f - g) / abs(g) for f, g in zip(fast, full, strict=True)]
    assert result["max_rel_gap_return"] == pytest.approx(max(gaps))
    s_gap = max(abs(a[n]["fast"]["success_rate"] - a[n]["full"]["success_rate"]) for n in AGENTS)
    assert result["max_success_gap"] == pytest.approx(s_gap)
    per_step = {
        m: sum(a[n][m]["env_step_wall_s"] for n in AGENTS) / sum(a[n][m]["steps"] for n in AGENTS)
        for m in ("fast", "full")
    }
    assert result["fast_speedup"] == pytest.approx(per_step["full"] / per_step["fast"])
    # random does worst in both modes, and full mode is the slower one per step
    assert fast[2] < min(fast[:2]) and full[2] < min(full[:2])
    assert result["fast_speedup"] > 1.0
    for n in AGENTS:
        agreement = a[n]["segment_success_agreement"]
        assert agreement is None or 0.5 <= agreement <= 1.0


def test_cli_prints_the_issue_keys(capsys):
    from hap_gym.cli import main

    argv = ["bench", "fidelity", ENV, "--agents", "greedy", "--episodes", "1", "--tasks", "1",
            "--seed", str(SEED), "--json"]  # fmt: skip
    assert main(argv) == 0
    r = json.loads(capsys.readouterr().out)
    for mode in ("fast", "full"):
        m = r["agents"]["greedy"][mode]
        assert {"mean_return", "success_rate", "exec_time_per_task_s", "steps_per_s"} <= set(m)
        assert np.isfinite(m["mean_return"]) and m["steps_per_s"] > 0
    assert r["spearman_return"] is None  # one agent: no ranking
    assert r["fast_speedup"] > 0
