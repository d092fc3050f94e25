"""The straight-line slot feature: which candidates it checks, that its values are the planner's
own straight-line check, that a policy without it gains it without changing a single logit, and
that a policy with it computes it itself in a raw env."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hap_gym.learning.features import (
    STRAIGHT_KEY,
    FeatureSpec,
    StraightFree,
    straight_free_obs,
    to_tensors,
)

ENV = "bookshelf-ur5"


def _obs(T=3, C=6, dof=2, base=0):
    """A structured observation: task 0 has 2 distinct candidates (repeated in its 6 slots),
    task 1 has 3 (one of them at base 1), task 2 is done (masked)."""
    rng = np.random.default_rng(0)
    cand = rng.uniform(-1, 1, (T, C, dof))
    count = np.array([2, 3, 1])
    for t in range(T):
        cand[t] = cand[t, np.arange(C) % count[t]]
    cand[0, 0] = [0.05, 0.0]  # nearest to q = 0
    cand[1, 2] = [0.0, 0.06]  # second nearest, but at the other base
    cand[1, 5] = cand[1, 2]
    cb = np.zeros((T, C), dtype=np.int64)
    cb[1, [2, 5]] = 1
    mask = np.ones((T, C), dtype=np.int8)
    mask[2] = 0
    poses = np.array([[0.0, 0, 0, 0], [1.0, 0, 0, 0]])
    obs = {
        "q": np.zeros(dof),
        "base": poses[base].copy(),
        "candidates": cand,
        "candidate_mask": mask,
        "candidate_base": cb,
        "candidate_count": count.astype(float),
    }
    return obs, poses


def test_straight_free_obs_checks_the_nearest_valid_candidates_at_the_current_base():
    obs, poses = _obs()
    calls = []

    def check(q, goals):
        calls.append(goals.copy())
        return goals[:, 0] > 0  # "free" iff the first joint is positive

    out = straight_free_obs(check, obs, 2, poses)[STRAIGHT_KEY]
    # the 2 nearest of the 4 distinct valid candidates at base 0 (task 1's third is at base 1)
    slots = [(0, 0), (0, 1), (1, 0), (1, 1)]
    d = {(t, c): np.linalg.norm(obs["candidates"][t, c]) for t, c in slots}
    near = sorted(d, key=d.get)[:2]
    assert len(calls) == 1 and calls[0].shape == (2, 2)
    assert (0, 0) in near  # the nearest candidate is always checked
    for t, c in slots:
        want = (1.0 if obs["candidates"][t, c, 0] > 0 else -1.0) if (t, c) in near else 0.0
        assert out[t, c] == want
    # repeats take their source's value; the other base's slots and masked tasks read 0
    assert np.array_equal(out[0], out[0, np.arange(6) % 2])
    assert np.array_equal(out[1], out[1, np.arange(6) % 3])
    assert out[1, 2] == 0 and out[1, 5] == 0 and not out[2].any()
    # at the other base only that base's candidate is a straight line from here
    obs1, _ = _obs(base=1)
    out1 = straight_free_obs(check, obs1, 8, poses)[STRAIGHT_KEY]
    assert np.count_nonzero(out1) == 2 and out1[1, 2] == out1[1, 5] == -1.0
    with pytest.raises(ValueError, match="straight_free must be an int >= 0"):
        FeatureSpec(dof=2, n_bases=1, q_home=(0.0, 0.0), straight_free=-1)
    assert FeatureSpec(2, 1, (0.0, 0.0), straight_free=4).slot_dim == 2 * 2 + 4 + 1 + 1


def test_the_feature_is_the_planners_straight_line_check_and_padding_keeps_the_policy():
    """On a real episode: every checked slot's value is `check_path` of the straight line on
    the planning model (the pipeline's first test), both signs occur, the blocked ones are not
    straight moves when planned; `pad_straight_free` leaves every logit of `ppo-ur5` as it was;
    a `LoadedPolicy` with the feature adds it to a raw observation exactly as the wrapper does."""
    from hap_gym.learning.inference import LoadedPolicy
    from hap_gym.learning.networks import pad_straight_free
    from hap_gym.motion.model import planning_model
    from hap_gym.motion.pipeline import check_path
    from hap_gym.training.common import learner_env
    from hap_gym.util.paths import assets_dir

    env = learner_env(ENV, 4, motion="fast", straight_free=16)
    try:
        assert isinstance(env, StraightFree)
        obs, _ = env.reset(seed=2024)
        assert env.observation_space.contains(obs)
        u = env.unwrapped
        sf = obs[STRAIGHT_KEY]
        ts, cs = np.nonzero(sf)
        assert (sf > 0).any() and (sf < 0).any()
        checker = planning_model(u.world)
        for t, c in zip(ts, cs, strict=True):
            line = np.vstack([obs["q"], obs["candidates"][t, c]])
            assert check_path(checker, line, u.planner.spec.validation_resolution) == (sf[t, c] > 0)
        t, c = ts[np.argmax(sf[ts, cs] < 0)], cs[np.argmax(sf[ts, cs] < 0)]
        res = u.planner.plan(obs["q"], obs["candidates"][t, c])
        assert res.source != "straight"
        pol = LoadedPolicy.from_dir(assets_dir() / "policies" / "ppo-ur5", env)
        padded = pad_straight_free(pol.module, 16)
        assert padded.spec.straight_free == 16 and padded.config() != pol.module.config()
        raw = {k: v for k, v in obs.items() if k != STRAIGHT_KEY}
        a, _ = pol.module(to_tensors(raw))
        b, _ = padded(to_tensors(obs))
        assert torch.equal(a, b)
        with torch.no_grad():
            padded.enc_slot.weight[:, -1] = 1.0  # now the feature matters
        on = LoadedPolicy(padded, {"policy": "pointer"}, env, "test")
        assert np.array_equal(on.prepare(raw)[STRAIGHT_KEY], sf)
        assert not np.array_equal(on.logits(raw), pol.logits(raw))
        with pytest.raises(ValueError, match="has the straight-line feature already"):
            pad_straight_free(padded, 16)
    finally:
        env.close()


def test_straight_free_is_ppo_of_a_pointer_policy_only():
    from hap_gym.cli import build_parser
    from hap_gym.config.training import TrainConfig

    args = build_parser().parse_args(
        ["train", ENV, "--out", "x", "--algo", "ppo", "--straight-free", "8"]
    )
    args.check(args)
    assert args.settings.straight_free == 8

    with pytest.raises(ValueError, match="straight_free is checked on each episode's scene"):
        TrainConfig(env=ENV, algo="bc", straight_free=8)
    with pytest.raises(ValueError, match="straight_free"):
        TrainConfig(env=ENV, algo="ppo", policy="mlp", straight_free=8)
    with pytest.raises(ValueError, match="straight_free"):
        TrainConfig(env=ENV, algo="ppo", straight_free=-1)
