"""Agents act from obs, info and the env's public view; agent files and motion settings are
validated by pydantic with errors that name the file and the field."""

from __future__ import annotations

import sys
import types
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from toy_collision import PointRobot

import hap_gym  # noqa: F401  (registers the envs)
from hap_gym.agents import Agent, AgentConfigError, Expert, SequencerAgent, make, make_sequencer
from hap_gym.config.agents import HAPOnlineSpec, available_agents, load_agent_config
from hap_gym.config.spec import MotionSpec, SpecError, load_env_spec
from hap_gym.envs.bookshelf import BookshelfEnv
from hap_gym.envs.wrappers import DiscreteActions
from hap_gym.motion.pipeline import SegmentPlanner
from hap_gym.util.paths import data_root, envs_dir

PLANNERS = ["hap", "hap-noprior", "robotsp", "cluster-rtsp", "greedy", "random"]


class PublicView:
    """Everything an agent may use of an env, and nothing else: the spaces, `problem()` and
    the decomposition (HAP's offline stage)."""

    def __init__(self, env: gym.Env) -> None:
        self._env = env.unwrapped
        self.action_space = self._env.action_space
        self.observation_space = self._env.observation_space
        self.decomposition = self._env.decomposition

    @property
    def unwrapped(self) -> PublicView:
        return self

    def problem(self):
        return self._env.problem()


@pytest.fixture(
    scope="module", params=["hap_gym/Bookshelf-UR5-v0", "hap_gym/Bookshelf-UR5Mobile-v0"]
)
def env(request):
    e = gym.make(request.param, num_tasks=3, motion="fast")
    yield e
    e.close()


# --- agents from observations ---------------------------------------------------------------


def _episode(env, agent, seed: int) -> tuple[list[tuple[int, int]], dict]:
    """One episode of `agent` from `reset(seed)`: its (task, candidate) choices and metrics."""
    obs, info = env.reset(seed=seed)
    agent.reset(obs, info)
    choices = []
    for _ in range(30):
        action = agent.act(obs, info)
        choices.append((int(action["task"]), int(action.get("candidate", 0))))
        obs, _, term, trunc, info = env.step(action)
        if term or trunc:
            break
    assert term
    return choices, info["metrics"]


#: tasks done (of 3) at seed 4 in fast mode, measured on 2026-12-21 (issue 21) on this code and
#: on the lead's motion changes of that day, the same on both and on both envs: every planner 3,
#: random 1. A floor (an agent that does better passes).
TASKS_DONE_AT_SEED_4 = {"random": 1}


@pytest.mark.parametrize("name", PLANNERS)
def test_agents_need_only_obs_info_and_the_public_view(env, name):
    """Through the public view an agent makes the same choices as with the whole env (an
    independent run of the same episode), and does at least the pinned number of tasks."""
    agent = make(name, PublicView(env))
    assert isinstance(agent, SequencerAgent)
    choices, m = _episode(env, agent, 4)
    assert m["tasks_done"] + m["tasks_failed"] == 3
    full_choices, full_m = _episode(env, make(name, env), 4)
    assert choices == full_choices
    keys = ("tasks_done", "tasks_failed", "segments", "failed_segments", "exec_time_s", "max_jerk")
    assert {k: m[k] for k in keys} == {k: full_m[k] for k in keys}
    assert m["tasks_done"] >= TASKS_DONE_AT_SEED_4.get(name, 3), "below the pinned figure"


@pytest.mark.parametrize("name", PLANNERS)
def test_planners_are_experts_reporting_their_own_subspaces(env, name):
    """Every planner is an `Expert`; its `task_subspaces()` is its own plan's match, mapped to
    the env's task indices (task 0, unreachable, is not in the plan's problem: the others
    shift), all -1 for the baselines."""
    agent = make(name, PublicView(env))
    assert isinstance(agent, Agent) and isinstance(agent, Expert)
    far = np.eye(4)
    far[:3, 3] = 10.0  # out of reach: FAILED at reset, left out of `problem()`
    env.reset(seed=4)
    poses = np.concatenate([far[None], env.unwrapped.problem()[0].poses[:2]])
    obs, info = env.reset(seed=4, options={"poses": poses})
    assert info["unreachable_tasks"] == [0]
    agent.reset(obs, info)
    sub = agent.task_subspaces()
    problem, ids = env.unwrapped.problem()
    assert ids.tolist() == [1, 2] and sub.shape == (3,) and sub[0] == -1
    if name.startswith("hap"):
        matched, _, _ = agent.sequencer.subspaces.match(problem)
        assert sub[1:].tolist() == matched.tolist() and (matched >= 0).any()
        assert agent.subspaces_used == len(set(matched[matched >= 0].tolist()))
    else:
        assert sub.tolist() == [-1, -1, -1] and agent.subspaces_used == 0


def test_expert_action_from_the_public_view(env):
    expert = make("hap", PublicView(env))
    obs, info = env.reset(seed=6)
    u = env.unwrapped
    for _ in range(30):
        a = expert.expert_action(obs, info)
        m = u.action_masks()
        assert m["task"][a["task"]] and (
            a["task"] == u.max_tasks or m["candidate"][a["task"], a["candidate"]]
        )
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    assert term


def test_agents_act_the_same_on_flattened_observations(env):
    flat = DiscreteActions(env)

    def episode(use_flat: bool) -> list[tuple[int, int]]:
        agent = make("greedy", env)  # straight seeds: flat actions lose nothing
        e = flat if use_flat else env
        obs, info = e.reset(seed=9)
        agent.reset(obs, info)
        out = []
        while True:
            a = agent.act(obs, info)
            out.append((int(a["task"]), int(a["candidate"])))
            obs, _, term, trunc, info = e.step(flat.to_index(a) if use_flat else a)
            if term or trunc:
                return out

    assert episode(True) == episode(False)


def test_act_before_reset_is_a_clear_error(env):
    env.reset(seed=0)
    obs, info = env.reset(seed=0)
    agent = make("greedy", env)
    with pytest.raises(RuntimeError, match="reset"):
        agent.act(obs, info)


# --- agent files ----------------------------------------------------------------------------


def test_every_shipped_agent_file_validates():
    names = available_agents()
    assert set(PLANNERS) <= set(names)
    for n in names:
        cfg = load_agent_config(n)
        assert cfg.source.endswith(f"{n}.yaml")
    assert load_agent_config("hap").seed_paths == "roadmap"
    assert load_agent_config("hap-noprior").seed_paths == "straight"


def test_sequencers_follow_their_files():
    from hap_gym.hap.offline import run_decomposition

    dec, _ = run_decomposition(load_env_spec("bookshelf-ur5"))
    noprior = make_sequencer("hap-noprior", dec)
    assert noprior.name == "hap-noprior" and noprior.roadmap_seeds is False
    assert noprior.online == load_agent_config("hap-noprior").online
    assert noprior.online.tsp_time_limit_s == 0.01  # the file's, not the model's default 0.03
    assert make_sequencer("hap", dec).roadmap_seeds is True
    with pytest.raises(ValueError, match="decomposition"):
        make_sequencer("hap")


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("kind: hap\nonline:\n  k_nearst: 3\n", "online.k_nearst"),
        ("kind: hap\nonline:\n  k_nearest: 0\n", "online.k_nearest"),
        ("kind: hap\nonline:\n  match_threshold: near\n", "online.match_threshold"),
        ("kind: hap\nseed_paths: curvy\n", "seed_paths"),
        ("kind: robotsp\nseed_paths: roadmap\n", "seed_paths"),  # no roadmap to seed from
        ("kind: cluster-rtsp\nkmax_cluster: 0\n", "kmax_cluster"),
        ("kind: greedy\nepsilon: 0.3\n", "epsilon"),
        ("kind: teleport\n", "kind"),
        ("seed_paths: straight\n", "kind"),
        ("kind: policy\n", "path"),
        ("- kind: hap\n", "mapping"),
        ("kind: [hap\n", "YAML"),
    ],
)
def test_agent_file_errors_name_file_and_field(tmp_path, text, field):
    path = tmp_path / "bad-agent.yaml"
    path.write_text(text)
    with pytest.raises(AgentConfigError) as err:
        load_agent_config(str(path))
    assert str(path) in str(err.value) and field in str(err.value)


def test_unknown_agent_names_the_known_ones():
    with pytest.raises(AgentConfigError, match="known are .*greedy"):
        make("no-such-agent", None)


# --- learned policies: the hook ---------------------------------------------------------------


def test_policy_agents_dispatch_to_the_policy_hook(env, tmp_path, monkeypatch):
    calls = []
    fake = types.ModuleType("hap_gym.agents.policy")
    fake.make_policy_agent = lambda path, e, seed_paths=None, name=None: (
        calls.append((path, e, seed_paths, name)) or "agent"
    )
    monkeypatch.setitem(sys.modules, "hap_gym.agents.policy", fake)
    assert make("policy:runs/bc", env) == "agent"
    f = tmp_path / "learned.yaml"
    f.write_text("kind: policy\npath: assets/policies/bc-ur5\nseed_paths: straight\n")
    assert make(str(f), env) == "agent"
    shipped = str(data_root() / "assets/policies/bc-ur5")
    assert calls == [("runs/bc", env, None, "policy:runs/bc"), (shipped, env, "straight", str(f))]
    with pytest.raises(AgentConfigError, match="policy:DIR"):
        make("policy:", env)


# --- motion settings ------------------------------------------------------------------------


def _env_file_with(tmp_path: Path, motion: dict) -> Path:
    raw = yaml.safe_load((envs_dir() / "bookshelf-ur5.yaml").read_text())
    raw["motion"] = motion
    path = tmp_path / "my-env.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


@pytest.mark.parametrize(
    ("motion", "field"),
    [
        ({"n_waypionts": 10}, "motion.n_waypionts"),
        ({"n_waypoints": 2}, "motion.n_waypoints"),
        ({"n_waypoints": 16.5}, "motion.n_waypoints"),
        ({"qp_solver": "gurobi"}, "motion.qp_solver"),
        ({"mode": "fast"}, "motion.mode"),  # the env's motion= argument chooses it
        ({"trust_shrink": 1.5}, "motion.trust_shrink"),
        ({"velocity_limit": -1.0}, "motion.velocity_limit"),
        ({"safety_margin": 0.1, "distance_margin": 0.05}, "distance_margin"),
    ],
)
def test_motion_errors_name_file_and_field(tmp_path, motion, field):
    path = _env_file_with(tmp_path, motion)
    with pytest.raises(SpecError) as err:
        load_env_spec(path)
    assert str(path) in str(err.value) and field in str(err.value)


def test_motion_settings_come_from_the_spec(tmp_path):
    spec = load_env_spec(_env_file_with(tmp_path, {"n_waypoints": 9, "velocity_limit": None}))
    assert spec.motion.n_waypoints == 9 and spec.motion.velocity_limit is None
    assert load_env_spec("bookshelf-ur5").motion.n_waypoints == 16


def test_motion_settings_built_directly_are_checked_too():
    with pytest.raises(ValueError, match="n_waypoints"):
        MotionSpec(n_waypoints=1)
    with pytest.raises(ValueError, match="distance_margin"):
        MotionSpec(safety_margin=0.1, distance_margin=0.05)
    with pytest.raises(ValueError, match="mode"):
        SegmentPlanner(PointRobot(), MotionSpec(), mode="turbo")
    assert np.isclose(MotionSpec(fallback_box_margin=None).fallback_time_limit, 2.0)


def test_a_hap_agent_file_without_seeds_seeds_with_the_roadmap(tmp_path):
    """`kind: hap` is HAP (roadmap seeds) unless the file says otherwise: it once defaulted to
    straight seeds, HAP-no-prior, while the sequencer's own default said roadmap."""
    path = tmp_path / "my-hap.yaml"
    path.write_text("kind: hap\n")
    cfg = load_agent_config(str(path))
    assert cfg.seed_paths == "roadmap" and cfg.online == HAPOnlineSpec()
    env = BookshelfEnv("bookshelf-ur5", num_tasks=4, motion="fast")
    try:
        obs, info = env.reset(seed=3)
        agent = make(str(path), env)
        agent.reset(obs, info)
        seeded = [s for s in agent.plan.steps if s.seed is not None and len(s.seed) > 2]
        assert seeded, "HAP's plan carries roadmap seeds"
        noprior = make("hap-noprior", env)
        noprior.reset(obs, info)
        assert [s.task for s in noprior.plan.steps] == [s.task for s in agent.plan.steps]
        assert all(s.seed is None for s in noprior.plan.steps)
    finally:
        env.close()


def test_readme_rollout_snippet_runs(capsys):
    """The README's Python rollout, as written but for a smaller, faster episode."""
    text = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    section = text[text.index("### A rollout from Python") :]
    start = section.index("```python\n") + len("```python\n")
    code = section[start : section.index("\n```", start)]
    fast = code.replace('num_tasks=10, motion="full"', 'num_tasks=3, motion="fast"')
    assert fast != code, "the snippet's gym.make line changed: update this test"
    namespace: dict = {}
    exec(compile(fast, "README.md", "exec"), namespace)
    m = namespace["info"]["metrics"]
    assert m["tasks"] == 3 and "planning_success_rate" in capsys.readouterr().out
    namespace["env"].close()
