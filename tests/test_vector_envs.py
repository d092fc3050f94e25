"""Gymnasium and SB3 citizenship: picklable spaces, episode statistics wrappers, vector envs
(Gymnasium sync / async stepped with `envs.action_space.sample()`, SB3 DummyVecEnv /
SubprocVecEnv, MaskablePPO), masks through `get_action_masks`, and the `invalid_action`
policies (raise, penalise, resample; "auto": raise for a single env, penalise in a vector env)."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import hap_gym  # noqa: F401  (registers the envs)
from hap_gym.envs.actions import (
    BatchedActions,
    BatchedIndices,
    InvalidChoice,
    MaskedDict,
    MaskedDiscrete,
    VectorAction,
)
from hap_gym.envs.bookshelf import DONE, FAILED, PENDING
from hap_gym.envs.wrappers import DiscreteActions

GYM_ID = "hap_gym/Bookshelf-UR5-v0"
KW = {"num_tasks": 2, "motion": "fast"}


def make_flat_env() -> gym.Env:
    """A subprocess worker's env factory (module level: pickled by reference)."""

    return DiscreteActions(gym.make(GYM_ID, **KW))


@pytest.fixture(scope="module")
def env():
    e = gym.make(GYM_ID, **KW)
    yield e
    e.close()


def _valid(u, action: dict) -> bool:
    m = u.action_masks()
    t = int(action["task"])
    return bool(m["task"][t] and (t == u.max_tasks or m["candidate"][t, int(action["candidate"])]))


def test_action_spaces_pickle_without_the_env(env):
    env.reset(seed=0)
    u = env.unwrapped
    space = pickle.loads(pickle.dumps(u.action_space))
    assert isinstance(space, MaskedDict) and space == u.action_space
    space.seed(1)
    assert all(_valid(u, space.sample()) for _ in range(20)), "the copied masks travel along"
    flat = DiscreteActions(env)
    fspace = pickle.loads(pickle.dumps(flat.action_space))
    assert isinstance(fspace, MaskedDiscrete)
    mask = flat.action_masks()
    fspace.seed(2)
    assert all(mask[fspace.sample()] for _ in range(20))
    for sp in (u.observation_space, flat.observation_space):
        assert pickle.loads(pickle.dumps(sp)) == sp


def test_sample_follows_the_masks_after_every_step(env):
    obs, _ = env.reset(seed=1)
    u = env.unwrapped
    u.action_space.seed(0)
    done = False
    while not done:
        a = u.action_space.sample()
        assert _valid(u, a)
        obs, _, term, trunc, _ = env.step(a)
        done = term or trunc
    # after the episode only "home" is valid: every sample goes home
    assert all(u.action_space.sample()["task"] == u.max_tasks for _ in range(10))
    # explicit masks (what a vector env's call("action_masks") returns) are used as given
    env.reset(seed=1)
    m = u.action_masks()
    m["task"][:] = False
    m["task"][1] = True
    picks = {u.action_space.sample(mask=m)["task"] for _ in range(10)}
    assert picks == {1}


def test_check_env_on_the_flat_wrapper(env):
    check_env(DiscreteActions(env), skip_render_check=True)


def test_sb3_check_env_on_the_dict_env(env):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    with pytest.warns(UserWarning, match="action space"):  # SB3 algorithms need flat actions
        sb3_checker.check_env(env.unwrapped, warn=True)


def _random_episode(e: gym.Env, seed: int) -> tuple[dict, list[float]]:
    """One episode of valid random actions: its last info and every step's reward."""
    e.reset(seed=seed)
    e.unwrapped.action_space.seed(seed)
    rewards = []
    while True:
        _, r, term, trunc, info = e.step(e.action_space.sample())
        rewards.append(float(r))
        if term or trunc:
            return info, rewards


def test_record_episode_statistics_owns_info_episode(env):
    """The wrapper's return and length are the episode's own: the rewards the loop saw, summed,
    and its step count (which, with valid actions, is the env's segment count)."""
    rec = gym.wrappers.RecordEpisodeStatistics(env)
    info, rewards = _random_episode(rec, 2)
    assert set(info["episode"]) == {"r", "l", "t"}
    assert info["episode"]["r"] == pytest.approx(sum(rewards), abs=1e-6)
    assert info["episode"]["l"] == len(rewards) == info["metrics"]["segments"]
    assert info["metrics"]["tasks"] == 2
    # the env's reward is minus the executed time, minus the penalty per failed move
    m = info["metrics"]
    expected = -m["exec_time_s"] - env.unwrapped.failure_penalty * m["failed_segments"]
    assert sum(rewards) == pytest.approx(expected, abs=1e-9)


def test_sb3_monitor_owns_info_episode(env):
    """Monitor's episode return and length equal the loop's summed rewards and step count, and
    its record of episodes holds that one episode."""
    monitor = pytest.importorskip("stable_baselines3.common.monitor")
    m = monitor.Monitor(env)
    info, rewards = _random_episode(m, 3)
    assert set(info["episode"]) == {"r", "l", "t"}
    assert info["episode"]["r"] == pytest.approx(sum(rewards), abs=1e-5)  # Monitor rounds to 6
    assert info["episode"]["l"] == len(rewards)
    assert m.get_episode_rewards() == [info["episode"]["r"]]
    assert m.get_episode_lengths() == [len(rewards)]
    done = info["metrics"]["tasks_done"]
    assert done == int((info["task_status"] == DONE).sum())
    assert done + info["metrics"]["tasks_failed"] == 2


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_gymnasium_sample_loop_runs_episodes_by_default(mode):
    """The loop people write: `envs.step(envs.action_space.sample())`. The parent's batched
    space does not know the workers' masks, so it draws masked tasks; by default ("auto") each
    sub-env penalises them (same observation, `-failure_penalty`) and the loop runs >= 2 full
    episodes per sub-env."""
    envs = gym.make_vec(GYM_ID, num_envs=2, vectorization_mode=mode, **KW)
    try:
        assert isinstance(envs.action_space, BatchedActions)
        assert envs.get_attr("invalid_action") == ("auto", "auto")
        penalty = envs.get_attr("failure_penalty")[0]
        obs, _ = envs.reset(seed=0)
        envs.action_space.seed(0)
        finished = np.zeros(2, dtype=int)
        invalid = 0
        for _ in range(200):
            before = {k: v.copy() for k, v in obs.items()}
            obs, reward, term, trunc, info = envs.step(envs.action_space.sample())
            assert reward.shape == (2,) and (reward <= 0).all()
            bad = info.get("_invalid_action", np.zeros(2, dtype=bool))
            for i in np.flatnonzero(bad):
                assert reward[i] == -penalty
                assert "masked" in info["invalid_action"][i] or "range" in info["invalid_action"][i]
                for k in obs:  # nothing moved
                    np.testing.assert_array_equal(obs[k][i], before[k][i], err_msg=k)
            invalid += int(bad.sum())
            if "metrics" in info:
                assert (info["_metrics"] == (term | trunc)).all()
            finished += term | trunc
            if (finished >= 2).all():
                break
        assert (finished >= 2).all(), finished
        assert invalid > 0, "the unmasked sample drew masked choices, and they were penalised"
    finally:
        envs.close()


def test_masked_batched_sample_steps_validly_with_raise():
    """`envs.action_space.sample(mask=envs.call("action_masks"))` draws a valid action for every
    sub-env: with `invalid_action="raise"` (passed through `make_vec`) no step raises."""
    envs = gym.make_vec(GYM_ID, num_envs=2, vectorization_mode="sync", invalid_action="raise", **KW)
    try:
        assert envs.get_attr("invalid_action") == ("raise", "raise")
        obs, _ = envs.reset(seed=0)
        envs.action_space.seed(1)
        finished = 0
        for _ in range(60):
            masks = envs.call("action_masks")
            actions = envs.action_space.sample(mask=masks)
            for i, m in enumerate(masks):
                t = int(actions["task"][i])
                assert m["task"][t] and (t == 2 or m["candidate"][t, actions["candidate"][i]])
            obs, reward, term, trunc, info = envs.step(actions)
            assert "invalid_action" not in info
            finished += int((term | trunc).sum())
            if finished >= 4:
                break
        assert finished >= 4
    finally:
        envs.close()


def test_gymnasium_vector_env_of_flat_wrappers_runs_by_default():
    """`DiscreteActions` sub-envs: the batched `MultiDiscrete`'s sample reaches each env marked
    as a vector env's action, so the default penalises masked indices there too."""
    envs = gym.make_vec(
        GYM_ID, num_envs=2, vectorization_mode="sync", wrappers=[DiscreteActions], **KW
    )
    try:
        assert isinstance(envs.action_space, BatchedIndices)
        envs.reset(seed=0)
        envs.action_space.seed(0)
        finished, invalid = 0, 0
        for _ in range(100):
            _, _, term, trunc, info = envs.step(envs.action_space.sample())
            invalid += int(info.get("_invalid_action", np.zeros(2, dtype=bool)).sum())
            finished += int((term | trunc).sum())
            if finished >= 4:
                break
        assert finished >= 4 and invalid > 0
    finally:
        envs.close()


def _sb3_vec_episodes(vec) -> list[dict]:
    from sb3_contrib.common.maskable.utils import get_action_masks
    from stable_baselines3.common.vec_env import VecMonitor

    vec = VecMonitor(vec)
    try:
        vec.seed(0)
        vec.reset()
        rng = np.random.default_rng(0)
        ended: list[dict] = []
        for _ in range(30):
            masks = get_action_masks(vec)
            assert masks.shape == (2, vec.action_space.n) and masks[:, -1].all()
            actions = np.array([rng.choice(np.flatnonzero(m)) for m in masks])
            _, reward, dones, infos = vec.step(actions)
            ended += [i for i, d in zip(infos, dones, strict=True) if d]
            if len(ended) >= 2:
                break
        return ended
    finally:
        vec.close()


def test_sb3_dummy_vec_env_with_vec_monitor():
    vec_env = pytest.importorskip("stable_baselines3.common.vec_env")
    pytest.importorskip("sb3_contrib")
    ended = _sb3_vec_episodes(vec_env.DummyVecEnv([make_flat_env, make_flat_env]))
    assert len(ended) >= 2
    for info in ended:
        assert set(info["episode"]) == {"r", "l", "t"} and "metrics" in info


def test_sb3_subproc_vec_env():
    vec_env = pytest.importorskip("stable_baselines3.common.vec_env")
    pytest.importorskip("sb3_contrib")
    # fork: quick to start; the env factories and the spaces still cross the pipes pickled
    vec = vec_env.SubprocVecEnv([make_flat_env, make_flat_env], start_method="fork")
    ended = _sb3_vec_episodes(vec)
    assert len(ended) >= 2
    for info in ended:
        assert info["metrics"]["tasks"] == 2 and "episode" in info


def test_sb3_subproc_vec_env_trains_maskable_ppo():
    """Training's own vector env (SubprocVecEnv of `DiscreteActions` envs, masks from the
    observations) and MaskablePPO: a few hundred steps learn without error. The sub-envs keep the
    "auto" default, which raises for SB3's plain actions: MaskablePPO took no masked one."""
    pytest.importorskip("sb3_contrib")
    from stable_baselines3.common.vec_env import SubprocVecEnv, VecMonitor

    from hap_gym.config.training import PPOSpec
    from hap_gym.training.common import EnvFactory
    from hap_gym.training.ppo import ObsActionMasks, make_model

    # `training.ppo.make_vec_env`'s stack, with fork workers (quick to start; same pipes)
    factory = EnvFactory("bookshelf-ur5", 2, None, "fast", None)
    vec = VecMonitor(ObsActionMasks(SubprocVecEnv([factory] * 2, start_method="fork")))
    vec.seed(0)
    try:
        assert vec.get_attr("invalid_action") == ["auto", "auto"]
        settings = PPOSpec(n_steps=64, batch_size=64, n_epochs=1, mlp_net_arch=(32,))
        model = make_model(vec, "mlp", settings, seed=0, net_config=None)
        before = [p.detach().clone() for p in model.policy.parameters()]
        model.learn(total_timesteps=256)
        assert model.num_timesteps == 256
        changed = [
            not np.array_equal(a, b.detach())
            for a, b in zip(before, model.policy.parameters(), strict=True)
        ]
        assert any(changed), "the update moved the weights"
        assert len(model.ep_info_buffer) >= 2  # VecMonitor saw whole episodes
    finally:
        vec.close()


# --- the invalid-action policies ------------------------------------------------------------


@pytest.fixture(scope="module")
def policy_envs():
    """One env per explicit policy (the module's `env` is the default, "auto")."""
    envs = {p: gym.make(GYM_ID, invalid_action=p, **KW) for p in ("raise", "penalise", "resample")}
    yield envs
    for e in envs.values():
        e.close()


def _a_task_done(e: gym.Env, seed: int) -> tuple[dict, int]:
    """Reset, then do task 0 (done or failed: either way masked after); the obs and its index."""
    e.reset(seed=seed)
    m = e.unwrapped.action_masks()
    c = int(np.flatnonzero(m["candidate"][0])[0])
    obs, *_ = e.step({"task": 0, "candidate": c, "seed_length": 0})
    assert obs["task_status"][0] in (DONE, FAILED) and not e.unwrapped.action_masks()["task"][0]
    return obs, c


def test_unknown_policy_is_refused_by_name():
    with pytest.raises(
        ValueError, match=r"invalid_action must be one of 'auto', 'raise'.*'ignore'"
    ):
        gym.make(GYM_ID, invalid_action="ignore", **KW)


def test_raise_and_auto_raise_for_a_single_env(env, policy_envs):
    """ "raise", and "auto" for an action given directly: today's `ValueError` naming the field;
    "raise" raises for a vector env's action too."""
    assert env.unwrapped.invalid_action == "auto"
    for e in (env, policy_envs["raise"]):
        _, c = _a_task_done(e, 5)
        with pytest.raises(ValueError, match=r"action\['task'\] = 0 is masked: task is"):
            e.step({"task": 0, "candidate": c})
    with pytest.raises(ValueError, match="masked"):
        policy_envs["raise"].step(VectorAction({"task": 0, "candidate": c}))


@pytest.mark.parametrize("bad", ["masked", "task_range", "candidate_range", "vector"])
def test_penalise_changes_nothing_and_costs_the_penalty(env, policy_envs, bad):
    """A masked or out-of-range choice: the same observation arrays, reward -failure_penalty,
    the error's text in `info["invalid_action"]`, no segment, the step counted. ("vector": the
    default env given a vector env's action.)"""
    e = env if bad == "vector" else policy_envs["penalise"]
    u = e.unwrapped
    obs, c = _a_task_done(e, 6)
    action = {
        "masked": {"task": 0, "candidate": c},
        "task_range": {"task": u.max_tasks + 1},
        "candidate_range": {"task": 1, "candidate": u.max_candidates},
        "vector": VectorAction({"task": 0, "candidate": c}),
    }[bad]
    with pytest.raises(ValueError) as raised:  # what "raise" says of the same action
        _raise_text(e, action)
    steps = u.ep.steps
    after, reward, term, trunc, info = e.step(action)
    for k in obs:
        np.testing.assert_array_equal(after[k], obs[k], err_msg=k)
    assert reward == -u.failure_penalty and not term and not trunc
    assert info["invalid_action"] == str(raised.value)
    assert "segment" not in info and u.ep.steps == steps + 1
    assert len(u.last_trajectory["Q"]) == 0


def _raise_text(e: gym.Env, action: dict) -> None:
    """Raise what the "raise" policy raises for `action` in `e`'s current state."""
    u = e.unwrapped
    saved = u.invalid_action
    u.invalid_action = "raise"
    try:
        e.step(dict(action))
    finally:
        u.invalid_action = saved


def test_penalised_steps_truncate_the_episode(policy_envs):
    """Penalised steps count: an agent that only asks for a masked task is truncated at
    `max_steps`, with the episode's metrics."""
    e = policy_envs["penalise"]
    u = e.unwrapped
    _, c = _a_task_done(e, 7)
    n = 1
    while True:
        _, r, term, trunc, info = e.step({"task": 0, "candidate": c})
        n += 1
        assert r == -u.failure_penalty
        if term or trunc:
            break
    assert trunc and not term and n == u.max_steps == 3 * u.max_tasks + 5
    assert info["metrics"]["segments"] == 1  # only the first move was planned


@pytest.mark.parametrize(
    "action",
    [
        {"task": 1.5},
        {"tsk": 0},
        {"task": 0, "candidate": 0, "seed_length": 2, "seed": np.zeros((3, 3))},
        {"task": 0, "candidate": 0, "seed_length": 1},
        "home",
    ],
)
def test_malformed_actions_raise_in_every_mode(env, policy_envs, action):
    for e in (env, *policy_envs.values()):
        obs, _ = e.reset(seed=5)
        for a in (action, VectorAction(action) if isinstance(action, dict) else action):
            with pytest.raises(ValueError) as raised:
                e.step(a)
            assert not isinstance(raised.value, InvalidChoice)
        assert e.unwrapped.ep.steps == 0


def test_resample_takes_a_valid_action_and_says_so(policy_envs):
    """ "resample": the action taken was valid before the step (drawn from the masks with the
    env's generator), the step happened (its segment is that move, its task left pending), and
    the same seed draws the same replacement."""
    e = policy_envs["resample"]
    u = e.unwrapped
    taken = []
    for _ in range(2):
        obs, c = _a_task_done(e, 8)
        masks = u.action_masks()
        steps = u.ep.steps
        after, reward, term, trunc, info = e.step({"task": 0, "candidate": c})
        assert "is masked" in info["invalid_action"]
        t, k = info["resampled_action"]["task"], info["resampled_action"]["candidate"]
        assert masks["task"][t] and (t == u.max_tasks or masks["candidate"][t, k])
        seg = info["segment"]
        assert seg["task"] == (-1 if t == u.max_tasks else t) and u.ep.steps == steps + 1
        if t < u.max_tasks:
            assert obs["task_status"][t] == PENDING and after["task_status"][t] != PENDING
            assert (after["task_status"][t] == DONE) == seg["success"]
        ok = seg["success"]
        assert reward == pytest.approx(-seg["exec_time_s"] if ok else -u.failure_penalty)
        taken.append((t, k))
    assert taken[0] == taken[1]
