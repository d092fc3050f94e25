"""Gymnasium and SB3 citizenship: picklable spaces, episode statistics wrappers, vector envs
(Gymnasium sync / async, SB3 DummyVecEnv / SubprocVecEnv), masks through `get_action_masks`."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import hap_gym  # noqa: F401  (registers the envs)
from hap_gym.envs.actions import MaskedDict, MaskedDiscrete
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


def _random_episode(e: gym.Env, seed: int) -> dict:
    e.reset(seed=seed)
    e.unwrapped.action_space.seed(seed)
    while True:
        _, _, term, trunc, info = e.step(e.action_space.sample())
        if term or trunc:
            return info


def test_record_episode_statistics_owns_info_episode(env):
    rec = gym.wrappers.RecordEpisodeStatistics(env)
    info = _random_episode(rec, 2)
    assert set(info["episode"]) == {"r", "l", "t"}
    assert info["metrics"]["tasks"] == 2 and info["episode"]["l"] == info["metrics"]["segments"]


def test_sb3_monitor_owns_info_episode(env):
    monitor = pytest.importorskip("stable_baselines3.common.monitor")
    m = monitor.Monitor(env)
    info = _random_episode(m, 3)
    assert set(info["episode"]) == {"r", "l", "t"}
    assert info["metrics"]["tasks_done"] + info["metrics"]["tasks_failed"] == 2
    assert m.get_episode_rewards() == [info["episode"]["r"]]


def _batched_sample(envs: gym.vector.VectorEnv, rng: np.random.Generator) -> dict:
    """One valid Dict action per sub-env, from the masks each reports, stacked."""
    space = envs.single_action_space
    space.seed(int(rng.integers(2**31)))
    acts = [space.sample(mask=m) for m in envs.call("action_masks")]
    return {k: np.stack([a[k] for a in acts]) for k in acts[0]}


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_gym_make_vec_runs_episodes(mode):
    envs = gym.make_vec(GYM_ID, num_envs=2, vectorization_mode=mode, **KW)
    try:
        assert isinstance(envs.single_action_space, MaskedDict)
        obs, _ = envs.reset(seed=0)
        assert obs["candidates"].shape[0] == 2
        rng = np.random.default_rng(0)
        finished = 0
        for _ in range(30):
            obs, reward, term, trunc, info = envs.step(_batched_sample(envs, rng))
            assert reward.shape == (2,) and (reward <= 0).all()
            if "metrics" in info:
                done = info["_metrics"]
                assert (done == (term | trunc)).all()
                finished += int(done.sum())
            if finished >= 2:
                break
        assert finished >= 2, "both sub-envs finish episodes"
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
