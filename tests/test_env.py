"""The Gymnasium environments: API conformance, masks, malformed actions, determinism, leaks."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pybullet as p
import pytest
from gymnasium.utils.env_checker import check_env

import hap_gym  # noqa: F401  (registers the envs)
from hap_gym.agents import make as make_agent
from hap_gym.envs.bookshelf import DONE, FAILED, PENDING
from hap_gym.envs.wrappers import DiscreteActions

ENV_IDS = [
    "hap_gym/Bookshelf-UR5-v0",
    "hap_gym/Bookshelf-Sawyer-v0",
    "hap_gym/Bookshelf-UR5Mobile-v0",
]


@pytest.fixture(scope="module", params=ENV_IDS)
def env(request):
    e = gym.make(request.param, num_tasks=3, motion="fast")
    yield e
    e.close()


def test_check_env(env):
    check_env(env.unwrapped, skip_render_check=True)


def test_registered_from_specs():
    for gid in ENV_IDS:
        assert gid in gym.registry


#: tasks done (of 3) at seed 11 in fast mode, measured on 2026-12-21 (issue 21) on this code and
#: on the lead's motion changes of that day: the planners did exactly these on both; random did
#: 1-3, so its figure is the lower one. A floor: an agent or a pipeline that fails more tasks
#: fails the test, one that does better passes.
TASKS_DONE_AT_SEED_11 = {
    "hap_gym/Bookshelf-UR5-v0": {
        "hap": 3, "hap-noprior": 3, "robotsp": 3, "cluster-rtsp": 2, "greedy": 3, "random": 1,
    },
    "hap_gym/Bookshelf-Sawyer-v0": {
        "hap": 3, "hap-noprior": 3, "robotsp": 3, "cluster-rtsp": 3, "greedy": 3, "random": 2,
    },
    "hap_gym/Bookshelf-UR5Mobile-v0": {
        "hap": 2, "hap-noprior": 2, "robotsp": 2, "cluster-rtsp": 2, "greedy": 2, "random": 1,
    },
}  # fmt: skip


@pytest.mark.parametrize(
    "agent", ["hap", "hap-noprior", "robotsp", "cluster-rtsp", "greedy", "random"]
)
def test_every_agent_finishes_an_episode(env, agent):
    """Each step's chosen task leaves pending (done iff its move succeeded) and its reward is
    the move's; the episode's metrics count exactly those steps, and the agent does at least
    the pinned number of tasks."""
    u = env.unwrapped
    obs, info = env.reset(seed=11)
    a = make_agent(agent, env)
    a.reset(obs, info)
    done = failed = 0
    for _ in range(50):
        action = a.act(obs, info)
        before = obs["task_status"].copy()
        obs, r, term, trunc, info = env.step(action)
        seg, t = info["segment"], int(action["task"])
        assert r == (-seg["exec_time_s"] if seg["success"] else -u.failure_penalty)
        if t < u.max_tasks:
            assert before[t] == PENDING and seg["task"] == t
            assert obs["task_status"][t] == (DONE if seg["success"] else FAILED)
            done, failed = done + seg["success"], failed + (not seg["success"])
        if term or trunc:
            break
    assert term, "the episode ends at home with no task pending"
    m = info["metrics"]
    assert m["tasks"] == 3 and (m["tasks_done"], m["tasks_failed"]) == (done, failed)
    assert done + failed == 3 and m["planning_success_rate"] == done / 3
    assert done >= TASKS_DONE_AT_SEED_11[env.spec.id][agent], (done, "below the pinned figure")
    assert u.at_home


def test_masks_forbid_exactly_the_invalid_choices(env):
    obs, _ = env.reset(seed=3)
    u = env.unwrapped
    m = u.action_masks()
    assert m["task"][: u.n_tasks].all() and m["task"][-1]
    assert not m["task"][u.n_tasks : u.max_tasks].any()
    # do the first task, then it is masked
    c = int(np.flatnonzero(m["candidate"][0])[0])
    obs, *_ = env.step({"task": 0, "candidate": c, "seed_length": 0})
    m = u.action_masks()
    assert not m["task"][0] and obs["task_status"][0] in (DONE, 3)
    with pytest.raises(ValueError, match="masked"):
        env.step({"task": 0, "candidate": c})
    if u.n_bases > 1 and not u.at_home:
        other = u.ep.slot_base != u.ep.base
        pend = u.ep.status == PENDING
        assert not (m["candidate"] & other & pend[:, None]).any(), "other bases only from home"


@pytest.mark.parametrize(
    ("action", "message"),
    [
        ({"task": 99}, "out of range"),
        ({"task": 0, "candidate": 10**6}, "out of range"),
        ({"task": 0, "candidate": 0, "seed_length": 2, "seed": np.zeros((3, 3))}, "shape"),
        ({"task": 0, "candidate": 0, "seed_length": 500}, "seed_length"),
        ({"task": 1.5}, "integer"),
        ({"tsk": 0}, "missing"),
        ("home", "dict"),
    ],
)
def test_malformed_actions_raise_and_leave_the_world_unchanged(env, action, message):
    obs, _ = env.reset(seed=5)
    u = env.unwrapped
    before = {k: v.copy() for k, v in obs.items()}
    with pytest.raises(ValueError, match=message):
        env.step(action)
    after = u._obs()
    for k in before:
        assert np.array_equal(before[k], after[k]), k


def test_same_seed_same_episode(env):
    o1, _ = env.reset(seed=21)
    o2, _ = env.reset(seed=21)
    for k in o1:
        assert np.array_equal(o1[k], o2[k])
    o3, _ = env.reset(seed=22)
    assert not np.array_equal(o1["task_poses"], o3["task_poses"])
    a = {"task": 0, "candidate": 0, "seed_length": 0}
    env.reset(seed=21)
    s1 = env.step(a)
    env.reset(seed=21)
    s2 = env.step(a)
    assert s1[1] == s2[1]
    for k in s1[0]:
        assert np.array_equal(s1[0][k], s2[0][k])


def test_resets_do_not_leak_bodies(env):
    u = env.unwrapped
    cid = u.world.client.id
    for s in range(100):
        env.reset(seed=s)
        expected = 1 + len(u.world.static_bodies) + len(u.world.object_bodies)
        assert u.world.client.getNumBodies() == expected
    assert u.world.client.id == cid and p.isConnected(physicsClientId=cid)


def test_envs_close_their_clients():
    ids = []
    for _ in range(3):
        e = gym.make(ENV_IDS[0], num_tasks=2, motion="fast")
        ids.append(e.unwrapped.world.client.id)
        e.close()
    assert not any(p.isConnected(physicsClientId=i) for i in ids)


def test_render_rgb_array():
    e = gym.make(ENV_IDS[0], num_tasks=2, motion="fast", render_mode="rgb_array")
    e.reset(seed=0)
    img = e.render()
    e.close()
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    assert img.std() > 5, "the image shows something"


def test_render_human_streams_every_step_to_the_viewer(tmp_path):
    import rerun as rr
    from rerun.chunk import RrdReader

    path = tmp_path / "live.rrd"
    rec = rr.RecordingStream(application_id="hap-gym-test")
    rec.save(path)
    e = gym.make(ENV_IDS[0], num_tasks=2, motion="fast", render_mode="human", viewer=rec)
    e.reset(seed=0)
    assert e.render() is None
    steps, done = 0, False
    while not done:
        _, _, term, trunc, _ = e.step(e.action_space.sample())
        steps, done = steps + 1, term or trunc
    e.close()
    rec.flush()
    rec.disconnect()
    rows: dict[str, list[int]] = {}
    for ch in RrdReader(path).store().stream():
        if "step" in ch.timeline_names:
            batch = ch.to_record_batch()
            rows.setdefault(ch.entity_path, []).extend(batch.column("step").to_pylist())
    root = "/bookshelf-ur5"
    assert f"{root}/tasks/status" in rows and f"{root}/robot/tool0" in rows
    assert sorted(rows[f"{root}/metrics/reward"]) == list(range(1, steps + 1))


def test_human_viewer_argument_is_checked():
    with pytest.raises(ValueError, match="render_mode='human'"):
        gym.make(ENV_IDS[0], num_tasks=2, motion="fast", viewer=object())
    with pytest.raises(TypeError, match="RecordingStream"):
        gym.make(ENV_IDS[0], num_tasks=2, motion="fast", render_mode="human", viewer=object())


def test_discrete_wrapper_masks_and_steps(env):
    """The flat index picks (task, candidate) = divmod(index, C); that task leaves pending (done
    iff its move succeeded), the observation is the env's own flattened, and the masks are the
    env's candidate masks then home."""
    w = DiscreteActions(env)
    u = env.unwrapped
    obs, _ = w.reset(seed=4)
    assert obs in w.observation_space
    mask = w.action_masks()
    assert mask.shape == (w.action_space.n,) and mask[-1]
    m = u.action_masks()
    np.testing.assert_array_equal(mask[:-1], m["candidate"].reshape(-1))
    a = int(np.flatnonzero(mask)[0])
    task, cand = divmod(a, u.max_candidates)
    assert obs["pending"][task] == 1 and w.to_dict_action(a)["candidate"] == cand
    obs, r, _, _, info = w.step(a)
    assert obs in w.observation_space
    seg = info["segment"]
    assert seg["task"] == task and obs["pending"][task] == 0
    assert obs["task_status"][task] == (DONE if seg["success"] else FAILED)
    assert r == (-seg["exec_time_s"] if seg["success"] else -u.failure_penalty)
    for k, v in u._obs().items():
        np.testing.assert_array_equal(obs[k], v.reshape(-1), err_msg=k)
    before = {k: v.copy() for k, v in obs.items()}
    with pytest.raises(ValueError, match="out of range"):
        w.step(w.action_space.n + 3)
    for k, v in u._obs().items():
        np.testing.assert_array_equal(before[k], v.reshape(-1), err_msg=k)


def test_sb3_check_env_on_wrapper(env):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3_checker.check_env(DiscreteActions(env), warn=True)


def test_expert_action_is_valid_from_any_state(env):
    obs, info = env.reset(seed=8)
    u = env.unwrapped
    expert = make_agent("hap", env)
    expert.reset(obs, info)
    first = expert.expert_action(obs, info)
    assert first["task"] == expert.act(obs, info)["task"], "from the start: the plan's first step"
    obs, *_ = env.step(first)
    for _ in range(3):
        a = expert.expert_action(obs, info)
        m = u.action_masks()
        assert m["task"][a["task"]]
        if a["task"] < u.max_tasks:
            assert m["candidate"][a["task"], a["candidate"]]
        obs, r, term, trunc, info = env.step(a)
        if term or trunc:
            break


def test_info_holds_scalars_and_the_trajectory_is_a_property(env):
    obs, info = env.reset(seed=2)
    u = env.unwrapped
    assert u.last_trajectory is None
    assert not {"trajectory", "seed_path", "episode", "metrics"} & set(info)
    seen_ok = False
    for _ in range(30):
        obs, _, term, trunc, info = env.step(env.action_space.sample())
        seg = info["segment"]
        assert all(np.isscalar(v) for v in seg.values()), "segment info is scalars only"
        traj = u.last_trajectory
        assert set(traj) == {"times", "Q", "seed_path"}
        if seg["success"]:
            seen_ok = True
            assert seg["failure"] == "" and len(traj["Q"]) == len(traj["times"]) >= 1
            assert np.allclose(traj["Q"][-1], obs["q"])
        else:
            assert seg["failure"] and len(traj["Q"]) == 0
        if traj["seed_path"] is not None:
            assert seg["seeded"] and traj["seed_path"].shape[1] == u.dof
        if term or trunc:
            break
    assert seen_ok and "metrics" in info and "episode" not in info
    assert info["metrics"] == u.episode_metrics()
    env.reset(seed=2)
    assert u.last_trajectory is None


@pytest.mark.parametrize("mode", ["fast", "full"])
def test_an_env_files_velocity_limit_rules_planning_retiming_and_measures(mode):
    """`motion.velocity_limit` overrides the robot's limits once, for everything: the planner's
    retiming, the planners' problem and the paper's measure. (The env used to pass the robot's
    own limits to the pipeline, which outranked the setting: planning and retiming ignored it
    while the env's measures used it.)"""
    from hap_gym.config.spec import load_env_spec
    from hap_gym.envs.bookshelf import BookshelfEnv
    from hap_gym.motion.measure import paper_measure
    from hap_gym.motion.timing import finite_difference_limits

    spec = load_env_spec("bookshelf-ur5")
    slow = spec.model_copy(
        update={"motion": spec.motion.model_copy(update={"velocity_limit": 0.5})}
    )
    e = BookshelfEnv(slow, num_tasks=2, motion=mode)
    try:
        assert np.all(e.planner.limits.vmax == 0.5) and e.env_spec.motion.velocity_limit == 0.5
        obs, _ = e.reset(seed=1)
        problem, _ = e.problem()
        assert np.all(problem.vmax == 0.5)
        moved = 0
        while True:
            mask = e.action_masks()
            task = int(np.flatnonzero(mask["task"])[0])
            cand = int(np.flatnonzero(mask["candidate"][task])[0]) if task < e.max_tasks else 0
            obs, _, term, trunc, info = e.step({"task": task, "candidate": cand})
            seg, traj = info["segment"], e.last_trajectory
            if seg["success"] and len(traj["Q"]) > 2:
                v, _ = finite_difference_limits(traj["times"], traj["Q"])
                assert v.max() <= 0.5 * 1.02, v.max()  # the retimer kept the override
                assert seg["exec_time_vmax_s"] > 0
                moved += 1
            if term or trunc:
                break
        assert moved >= 1
    finally:
        e.close()
    # the measure itself is the law at those limits
    path = np.array([[0.0] * 6, [1.0] + [0.0] * 5])
    assert paper_measure(path, np.full(6, 0.5), 16).exec_time_s == pytest.approx(2.0)
