"""Full mode on a BIT* work budget (`motion_settings={"fallback_max_checks": N}`): an episode
whose moves fall back to BIT* plays out the same on a loaded machine as on an idle one."""

from __future__ import annotations

import json
import time

import numpy as np

import hap_gym
import hap_gym.motion.pipeline as pipeline
from hap_gym.agents import make as make_agent
from hap_gym.runner import run_episode

ENV = "bookshelf-ur5"
BUDGET = 20_000


class _Loaded:
    """A planning model whose validity calls first sleep: a machine under load."""

    def __init__(self, model, delay_s: float) -> None:
        self.model, self.delay_s = model, delay_s
        self.dof, self.lower, self.upper = model.dof, model.lower, model.upper

    def are_valid(self, Q):
        time.sleep(self.delay_s)
        return self.model.are_valid(Q)


def _moves(record) -> str:
    """A run's segments without their wall-clock fields, as text (NaN equals NaN)."""
    kept = [{k: v for k, v in s.items() if "time" not in k or k == "exec_time_s"}
            for s in record.segments]  # fmt: skip
    return json.dumps(kept, sort_keys=True)


def test_a_full_mode_episode_on_the_work_budget_does_not_depend_on_load(monkeypatch):
    env = hap_gym.make_env(
        ENV, num_tasks=4, motion="full", motion_settings={"fallback_max_checks": BUDGET}
    )
    assert env.unwrapped.motion_spec.fallback_max_checks == BUDGET
    plan = pipeline.plan_bitstar
    runs, calls = [], []
    for delay in (0.0, 2e-4):

        def planned(model, *args, _delay=delay, **kwargs):
            res = plan(_Loaded(model, _delay) if _delay else model, *args, **kwargs)
            calls.append((_delay, res.status, res.checks, res.time_s))
            return res

        monkeypatch.setattr(pipeline, "plan_bitstar", planned)
        trajectories: list[dict] = []
        rec = run_episode(
            env, make_agent("random", env), 31,
            on_step=lambda *a, _t=trajectories: _t.append(env.unwrapped.last_trajectory),
        )  # fmt: skip
        runs.append((rec, trajectories))
    (a, qa), (b, qb) = runs
    assert _moves(a) == _moves(b) and a.episode_return == b.episode_return
    for x, y in zip(qa, qb, strict=True):
        np.testing.assert_array_equal(x["Q"], y["Q"])
        np.testing.assert_array_equal(x["times"], y["times"])
    idle = [c for c in calls if c[0] == 0.0]
    loaded = [c for c in calls if c[0] > 0.0]
    assert [c[1:3] for c in idle] == [c[1:3] for c in loaded]
    spent = [c for c in idle if c[2] >= BUDGET]
    assert spent, "no BIT* call reached the budget: the episode does not test it"
    assert all(c[2] < BUDGET + 1000 for c in spent)  # stopped at the budget (within an edge)
    assert sum(c[3] for c in loaded) > sum(c[3] for c in idle)  # the load did slow it
    env.close()
