"""The pointer policy and checkpoints, without an env: equivariance, masking, safe round trips."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("sb3_contrib")

from gymnasium import spaces  # noqa: E402

from hap_gym.learning.checkpoint import (  # noqa: E402
    CheckpointError,
    check_compatible,
    load_policy,
    read_manifest,
    save_policy,
)
from hap_gym.learning.features import FeatureSpec  # noqa: E402
from hap_gym.learning.networks import PointerNet, PointerPolicy  # noqa: E402

T, C, D = 4, 6, 6


def _obs(rng: np.random.Generator, at_home: int = 0, subspace: bool = False) -> dict:
    status = np.array([1, 1, 2, 1])
    # as the env fills slots: each task's `count` distinct candidates repeated cyclically
    count = np.array([C, 4, C, 3])
    idx = np.arange(C)[None, :] % count[:, None]
    cands = np.take_along_axis(rng.uniform(-3, 3, (T, C, D)), idx[:, :, None], axis=1)
    base = np.take_along_axis(rng.integers(0, 2, (T, C)), idx, axis=1)
    mask = np.take_along_axis((rng.random((T, C)) < 0.7).astype(np.int8), idx, axis=1)
    mask[status != 1] = 0
    obs = {
        "q": rng.uniform(-3, 3, D),
        "base": np.zeros(4),
        "at_home": np.array([at_home], dtype=np.int8),
        "task_poses": rng.normal(size=(T, 7)),
        "task_status": status,
        "pending": (status == 1).astype(np.int8),
        "candidates": cands,
        "candidate_mask": mask,
        "candidate_base": base,
        "candidate_count": count.astype(float),
    }
    if subspace:
        obs["candidate_subspace"] = np.take_along_axis(rng.integers(0, 4, (T, C)), idx, axis=1)
        obs["candidate_subspace_dist"] = np.take_along_axis(rng.random((T, C)), idx, axis=1)
        obs["q_subspace"] = np.array([rng.integers(0, 4)])
    return obs


def _net(subspace: bool = False, seed: int = 0) -> PointerNet:
    torch.manual_seed(seed)
    spec = FeatureSpec(
        dof=D,
        n_bases=2,
        q_home=(0.1,) * D,
        n_subspaces=3 if subspace else 0,
        current_subspace=subspace,
    )
    return PointerNet(spec, hidden=16).eval()


def _t(obs: dict) -> dict:
    return {k: torch.as_tensor(np.asarray(v)).float().unsqueeze(0) for k, v in obs.items()}


@pytest.mark.parametrize("subspace", [False, True])
def test_pointer_is_permutation_equivariant_over_tasks(subspace):
    rng = np.random.default_rng(1)
    net = _net(subspace)
    obs = _obs(rng, subspace=subspace)
    perm = np.array([2, 0, 3, 1])
    permuted = {
        k: (np.asarray(v)[perm] if np.ndim(v) >= 1 and np.shape(v)[0] == T and k != "q" else v)
        for k, v in obs.items()
    }
    with torch.no_grad():
        a, va = net(_t(obs))
        b, vb = net(_t(permuted))
    a, b = a[0].numpy(), b[0].numpy()
    slots_a, slots_b = a[:-1].reshape(T, C), b[:-1].reshape(T, C)
    np.testing.assert_allclose(slots_b, slots_a[perm], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(b[-1], a[-1], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(vb.numpy(), va.numpy(), rtol=1e-5, atol=1e-5)
    assert np.isfinite(slots_a[obs["candidate_mask"] > 0]).all()
    valid = np.flatnonzero(obs["candidate_mask"][1] > 0)  # task 1 repeats 4 candidates
    assert len(valid) > 0
    np.testing.assert_array_equal(slots_a[1][valid], slots_a[1][valid % 4])


def test_pointer_same_weights_serve_other_task_counts():
    rng = np.random.default_rng(2)
    net = _net()
    obs = _obs(rng)
    big = {
        k: (np.concatenate([v, np.zeros_like(v)]) if np.ndim(v) and np.shape(v)[0] == T else v)
        for k, v in obs.items()
        if k != "q"
    }
    big["q"] = obs["q"]
    with torch.no_grad():
        a, _ = net(_t(obs))
        b, _ = net(_t(big))  # 8 tasks, the last 4 padding
    assert b.shape[-1] == 2 * T * C + 1
    np.testing.assert_allclose(b[0, : T * C].numpy(), a[0, :-1].numpy(), rtol=1e-5, atol=1e-5)
    assert torch.isinf(b[0, T * C : 2 * T * C]).all()


def test_masked_slots_get_zero_probability_in_net_and_maskableppo_policy():
    rng = np.random.default_rng(3)
    net = _net()
    obs = _obs(rng, at_home=0)
    mask = np.r_[obs["candidate_mask"].reshape(-1) > 0, True]
    with torch.no_grad():
        p = torch.softmax(net(_t(obs))[0], -1)[0].numpy()
    assert (p[~mask] == 0).all() and p[mask].sum() == pytest.approx(1.0, abs=1e-5)
    # at home with a valid task, home (a zero-cost no-op) is masked too
    home = _obs(rng, at_home=1)
    with torch.no_grad():
        assert torch.softmax(net(_t(home))[0], -1)[0, -1] == 0
    # the sb3-contrib policy: flat Dict observation, masks from the env's action_masks()
    flat_space = spaces.Dict(
        {k: spaces.Box(-10, 10, (int(np.size(v)),), dtype=np.float32) for k, v in obs.items()}
    )
    pol = PointerPolicy(
        flat_space, spaces.Discrete(T * C + 1), lambda _: 1e-3, net_config=net.config()
    )
    flat = {k: torch.as_tensor(np.asarray(v).reshape(1, -1)).float() for k, v in obs.items()}
    env_mask = mask.copy()
    env_mask[np.flatnonzero(mask[:-1])[0]] = False  # the env may forbid more than the obs says
    dist = pol.get_distribution(flat, action_masks=env_mask[None])
    probs = dist.distribution.probs[0].detach().numpy()
    assert (probs[~env_mask] == 0).all()
    actions, values, logp = pol(flat, action_masks=env_mask[None])
    assert env_mask[int(actions[0])] and values.shape == (1, 1)
    v, lp, ent = pol.evaluate_actions(flat, actions, action_masks=env_mask[None])
    assert torch.allclose(lp, logp) and torch.isfinite(ent).all()


def _fake_env(name="bookshelf-ur5", tasks=4, cands=C):
    u = SimpleNamespace(
        env_spec=SimpleNamespace(name=name),
        dof=D,
        n_bases=2,
        max_tasks=tasks,
        max_candidates=cands,
    )
    return SimpleNamespace(unwrapped=u)


def _manifest(kind="pointer", env=None, net=None):
    from hap_gym.learning.checkpoint import env_shape

    env = env or _fake_env()
    return {
        "env": env.unwrapped.env_spec.name,
        "policy": kind,
        "net": net or {},
        "env_shape": env_shape(env),
    }


def test_checkpoint_round_trips_bit_exactly_without_pickle(tmp_path):
    net = _net(subspace=True, seed=5)
    save_policy(tmp_path, net.state_dict(), _manifest(net=net.config()))
    raw = (tmp_path / "weights.safetensors").read_bytes()
    n = int.from_bytes(raw[:8], "little")  # safetensors: u64 header length, JSON header, data
    assert raw[8:9] == b"{" and json.loads(raw[8 : 8 + n])
    assert b"\x80\x04" not in raw[:2]  # not a pickle stream
    state, man = load_policy(tmp_path)
    ref = net.state_dict()
    assert set(state) == set(ref)
    for k, v in ref.items():
        assert state[k].dtype == v.dtype and torch.equal(state[k], v), k
    net2 = PointerNet.from_config(man["net"])
    net2.load_state_dict(state)
    obs = _t(_obs(np.random.default_rng(0), subspace=True))
    with torch.no_grad():
        assert torch.equal(net(obs)[0], net2.eval()(obs)[0])


def test_mismatched_checkpoint_is_refused(tmp_path):
    man = _manifest(env=_fake_env("bookshelf-sawyer"))
    with pytest.raises(CheckpointError, match="trained on env 'bookshelf-sawyer'"):
        check_compatible(man, _fake_env())
    # a flat MLP built for a larger action space
    big = _manifest("mlp", env=_fake_env(tasks=10))
    with pytest.raises(CheckpointError, match="action space 61 vs 25 actions"):
        check_compatible(big, _fake_env(tasks=4))
    # the pointer serves any task count, but not another candidate layout
    check_compatible(_manifest(env=_fake_env(tasks=10)), _fake_env(tasks=4))
    with pytest.raises(CheckpointError, match="max_candidates = 12"):
        check_compatible(_manifest(env=_fake_env(cands=12)), _fake_env())
    # tampered weights and SB3 zips
    net = _net()
    save_policy(tmp_path / "p", net.state_dict(), _manifest(net=net.config()))
    w = tmp_path / "p" / "weights.safetensors"
    w.write_bytes(w.read_bytes()[:-4] + b"\0\0\0\1")
    with pytest.raises(CheckpointError, match="sha256"):
        load_policy(tmp_path / "p")
    (tmp_path / "z").mkdir()
    (tmp_path / "z" / "model.zip").write_bytes(b"PK")
    with pytest.raises(CheckpointError, match="does not load SB3 .zip"):
        read_manifest(tmp_path / "z")


def test_subspace_feature_labels_nearest_mapped_node_and_skips_repeats():
    from tiny_decomposition import tiny_decomposition

    from hap_gym.config.agents import HAPOnlineSpec
    from hap_gym.hap.subspaces import Subspaces
    from hap_gym.learning.features import subspace_obs

    rng = np.random.default_rng(4)
    configs = rng.uniform(-3, 3, (2, 5, D))  # 2 subspaces x 5 nodes
    sol = np.array([[0, 0, -1, 0, 0], [-1, 0, 0, 0, -1]])
    dec = tiny_decomposition(configs, sol >= 0)
    lab = Subspaces(dec, HAPOnlineSpec(match_threshold=0.7))
    obs = _obs(rng)
    cands = obs["candidates"].copy()
    cands[1, 0] = configs[1, 2] + 0.01  # near subspace 1's node 2 (task 1 repeats 4 candidates)
    cands[1, 1] = configs[0, 2]  # subspace 0's node 2 is not mapped
    sub, node, _ = lab.label(cands[1, :2])
    assert sub[0] == 1 and node[0] == 2 and node[1] != 2
    cyc = np.take_along_axis(
        cands, (np.arange(C)[None] % obs["candidate_count"][:, None].astype(int))[:, :, None], 1
    )  # noqa: E501
    every = {k: v for k, v in obs.items() if k != "candidate_count"}
    full = subspace_obs(lab, {**every, "candidates": cyc})
    fast = subspace_obs(lab, {**obs, "candidates": cyc})
    for k in full:
        np.testing.assert_array_equal(full[k], fast[k])
    # the robot's own subspace: its nearest mapped node's, and none (K) at home
    away = {**obs, "candidates": cyc, "q": configs[1, 3] + 0.01, "at_home": np.array([0])}
    assert subspace_obs(lab, away)["q_subspace"].tolist() == [1]
    home = {**away, "at_home": np.array([1])}
    assert subspace_obs(lab, home)["q_subspace"].tolist() == [2]
    # labels are kept while the candidates stay (an episode) and redone when they change
    subspace_obs(lab, away)
    kept = lab._memo[2]
    np.testing.assert_array_equal(
        subspace_obs(lab, home)["candidate_subspace"], full["candidate_subspace"]
    )
    assert lab._memo[2] is kept
    moved = cyc.copy()
    moved[1, 0] = configs[0, 0]  # now near subspace 0's node 0
    assert subspace_obs(lab, {**away, "candidates": moved})["candidate_subspace"][1, 0] == 0


def test_roadmap_seeds_change_subspace_through_home_and_hybrid_goes_straight_inside_one():
    from tiny_decomposition import tiny_decomposition

    from hap_gym.config.agents import HAPOnlineSpec
    from hap_gym.hap.subspaces import Subspaces

    # two subspaces of a chain of 4 nodes each, in 2-D: subspace 0 along +x, 1 along +y
    home = np.zeros(2)
    configs = np.zeros((2, 4, 2))
    configs[0, :, 0] = configs[1, :, 1] = [1.0, 2.0, 3.0, 4.0]
    dec = tiny_decomposition(configs, np.ones((2, 4), dtype=bool), home=home)
    ss = Subspaces(dec, HAPOnlineSpec(match_threshold=0.3))
    assert ss.entry == {0: 0, 1: 0}  # the mapped configuration nearest home
    a, b = configs[0, 3], configs[1, 2]
    path = ss.seed_path(a, False, b, False)  # subspace 0 → 1: back, home, out
    np.testing.assert_allclose(path, np.vstack([configs[0, ::-1], home, configs[1, :3]]))
    inside = ss.seed_path(configs[0, 3], False, configs[0, 1], False)
    np.testing.assert_allclose(inside, configs[0, [3, 2, 1]])
    np.testing.assert_allclose(ss.seed_path(a, False, home, True)[-2:], [[1, 0], [0, 0]])
    assert ss.seed_path(a, False, np.array([9.0, 9.0]), False) is None  # unmapped: straight
    assert ss.seed_path(configs[0, 3], False, configs[0, 1], False, within_subspace=False) is None
    np.testing.assert_allclose(ss.seed_path(a, False, b, False, within_subspace=False), path)
