"""The one episode runner and summary: the record holds the reset info's fields, each step's
segment with the acting agent's subspace, the agent's own times; observers hear of the agent
after its reset; `summarize` is checked against figures computed by hand."""

from __future__ import annotations

import math
import time

import gymnasium as gym
import numpy as np
import pytest

import hap_gym
from hap_gym.agents import Agent, AgentWrapper, Expert, make
from hap_gym.runner import RESET_FIELDS, AgentObserver, EpisodeRecord, run_episode, summarize

TASKS = 3


@pytest.fixture(scope="module")
def env():
    e = hap_gym.make_env("bookshelf-ur5", num_tasks=TASKS, motion="fast")
    yield e
    e.close()


class SlowReset(AgentWrapper):
    """An agent that spends `delay` seconds in its reset (a stand-in for a long plan)."""

    def __init__(self, agent: Agent, delay: float) -> None:
        super().__init__(agent)
        self.delay, self.name = delay, "slow"

    def reset(self, obs, info) -> None:
        time.sleep(self.delay)
        self.agent.reset(obs, info)


class Observer(gym.Wrapper):
    """An env wrapper that is an `AgentObserver`: records when it hears of the agent."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.events: list[str] = []

    def reset(self, **kw):
        self.events.append("reset")
        return self.env.reset(**kw)

    def step(self, action):
        self.events.append("step")
        return self.env.step(action)

    def on_agent_reset(self, agent) -> None:
        self.events.append(f"agent {agent.name}: {agent.task_subspaces().tolist()}")


def test_record_of_a_hap_episode(env):
    agent = make("hap", env)
    assert isinstance(agent, Agent) and isinstance(agent, Expert)
    seen = []
    rec = run_episode(env, agent, 4, on_step=lambda *a: seen.append(a[-1]["segment"]["task"]))
    obs, info = env.reset(seed=4)  # the same episode again: the record holds its reset info
    for k in ("resampled_tasks", "candidates_cut", "objects"):
        assert getattr(rec, k) == info[k], k
    assert rec.unreachable_tasks == list(info["unreachable_tasks"])
    assert rec.steps == len(rec.segments) == len(rec.decision_times_s) == len(seen)
    assert [s["task"] for s in rec.segments] == seen
    assert rec.metrics["segments"] == rec.steps and rec.terminated and not rec.truncated
    assert rec.agent == "hap" and rec.seed == 4
    # the subspaces are HAP's own match of this episode's tasks, on every task segment
    problem, ids = env.unwrapped.problem()
    sub, _, _ = agent.sequencer.subspaces.match(problem)
    expected = np.full(TASKS, -1)
    expected[ids] = sub
    np.testing.assert_array_equal(rec.task_subspaces, expected)
    assert (rec.task_subspaces >= 0).any()
    for s in rec.segments:
        assert s["subspace"] == (expected[s["task"]] if s["task"] >= 0 else -1)
    assert rec.subspaces_used == len(set(expected[expected >= 0].tolist())) >= 1
    assert rec.sequencing_time_s == agent.plan.sequencing_time_s > 0
    row = rec.row()
    assert row["return"] == rec.episode_return and row["tasks"] == TASKS
    assert set(RESET_FIELDS) <= set(row)


def test_agents_without_subspaces_report_none(env):
    rec = run_episode(env, make("greedy", env), 4)
    assert rec.task_subspaces.tolist() == [-1] * TASKS and rec.subspaces_used == 0
    assert all(s["subspace"] == -1 for s in rec.segments)


def test_the_agents_reset_counts_towards_its_first_decision(env):
    rec = run_episode(env, SlowReset(make("greedy", env), 0.2), 4)
    assert rec.decision_times_s[0] >= 0.2
    assert max(rec.decision_times_s[1:]) < 0.2
    assert rec.reset_time_s > 0 and len(rec.step_times_s) == rec.steps


def test_an_observing_env_hears_of_the_agent_after_its_reset(env):
    w = Observer(env)
    assert isinstance(w, AgentObserver) and not isinstance(env, AgentObserver)
    agent = make("hap", w)
    rec = run_episode(w, agent, 4)
    assert w.events[0] == "reset"
    assert w.events[1] == f"agent hap: {rec.task_subspaces.tolist()}"
    assert w.events[2:] == ["step"] * rec.steps


def _row(**kw):
    base = dict(
        tasks=2, tasks_done=2, motion_planning_time_s=1.0, exec_time_per_task_s=0.5,
        exec_time_vmax_per_task_s=0.4, max_jerk=[], max_jerk_toppra=[], sequencing_time_s=0.1,
        subspaces_used=1, segments=3, failed_segments=0, fallback_segments=0, truncated=False,
        decision_times_s=[], **{"return": -1.0},
    )  # fmt: skip
    return {**base, **kw}


def test_summarize_by_hand():
    rows = [
        _row(tasks_done=1, max_jerk=[1.0, 3.0], max_jerk_toppra=[10.0, math.nan],
             decision_times_s=[0.001, 0.003], **{"return": -2.0}),
        _row(tasks=3, tasks_done=3, motion_planning_time_s=3.0, max_jerk=[5.0], failed_segments=1,
             fallback_segments=2, truncated=True, decision_times_s=[0.002], subspaces_used=2,
             exec_time_vmax_per_task_s=0.2, **{"return": -4.0}),
    ]  # fmt: skip
    s = summarize(rows)
    assert s["episodes"] == 2
    assert s["success_rate"] == pytest.approx(4 / 5)
    assert s["motion_planning_time_s"] == pytest.approx(2.0)
    assert s["exec_time_vmax_per_task_s"] == pytest.approx(0.3)
    assert s["max_jerk_mean"] == pytest.approx(3.0) and s["max_jerk_std"] == pytest.approx(
        np.std([1.0, 3.0, 5.0])
    )
    assert s["max_jerk_toppra_mean"] == 10.0 and s["max_jerk_toppra_std"] == 0.0  # NaN left out
    assert s["decision_time_ms"] == pytest.approx(2.0)
    assert s["mean_return"] == -3.0 and s["std_return"] == 1.0
    assert s["segments"] == 6 and s["failed_segments"] == 1 and s["fallback_segments"] == 2
    assert s["segment_success_rate"] == pytest.approx(5 / 6)
    assert s["truncated_episodes"] == 1 and s["subspaces_used"] == 1.5
    none = summarize([_row(decision_times_s=None)])
    assert none["max_jerk_mean"] is None and none["decision_time_ms"] is None
    with pytest.raises(ValueError, match="at least one"):
        summarize([])


def test_summarize_takes_records_and_their_rows_alike(env):
    recs = [run_episode(env, make("greedy", env), s) for s in (1, 2)]
    assert isinstance(recs[0], EpisodeRecord)
    assert summarize(recs) == summarize([r.row() for r in recs])
    s = summarize(recs)
    done = sum(r.metrics["tasks_done"] for r in recs)
    assert s["success_rate"] == done / (2 * TASKS)
    assert s["mean_return"] == np.mean([r.episode_return for r in recs])


def test_a_penalised_invalid_action_is_counted_not_a_crash():
    """With `invalid_action="penalise"` a masked action makes no segment: the runner counts it
    and goes on (the step counts towards the episode's return and truncation)."""
    import numpy as np

    env = hap_gym.make_env("bookshelf-ur5", num_tasks=2, motion="fast", invalid_action="penalise")

    class Stubborn:
        name, sequencing_time_s, subspaces_used = "stubborn", 0.0, 0

        def reset(self, obs, info):
            self.n = 0

        def task_subspaces(self):
            return np.full(2, -1)

        def act(self, obs, info):
            self.n += 1
            task = 0 if self.n > 1 else 2  # home from home first, then task 0 again and again
            return {"task": task, "candidate": 0, "seed_length": 0}

    try:
        rec = run_episode(env, Stubborn(), 3)
    finally:
        env.close()
    assert rec.truncated and rec.invalid_actions == rec.steps - len(rec.segments) > 0
    assert rec.episode_return <= -env.unwrapped.failure_penalty * rec.invalid_actions
