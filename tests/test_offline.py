"""HAP's offline stage on the real bookshelf: a small task space, checked edge by edge."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hap_gym.cli.inputs import load_user_poses  # a CLI input check (moved from hap.offline)
from hap_gym.config.spec import load_env_spec
from hap_gym.hap.decomposition import CacheMismatch, Decomposition
from hap_gym.hap.offline import load_hap_params, run_decomposition
from hap_gym.scene.taskspace import grid_poses
from hap_gym.scene.world import World


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """bookshelf-ur5 with every 3rd grid pose of the bottom-left cell and front plane."""
    cache = tmp_path_factory.mktemp("cache")
    mp = pytest.MonkeyPatch()
    mp.setenv("HAP_GYM_CACHE", str(cache))
    spec = load_env_spec("bookshelf-ur5")
    P = grid_poses(spec)
    pos = P[:, :3, 3]
    sel = (pos[:, 1] < 0.0) & (pos[:, 2] < 0.55)
    poses = P[sel]
    params = load_hap_params(spec, {"max_subspaces": 3, "num_roots": 3, "min_subspace_size": 2})
    dec, info = run_decomposition(spec, params=params, poses=poses)
    yield spec, params, poses, dec, info, cache
    mp.undo()


def test_every_edge_is_within_epsilon_and_collision_free(small):
    spec, params, _, dec, info, _ = small
    assert info["cache"] == "miss" and dec.n_subspaces >= 1
    assert dec.gha_violations() == 0
    with World(spec) as world:
        for k in range(dec.n_subspaces):
            E = dec.subspace_edges(k)
            for u, v in E:
                qa, qb = dec.configs[k, u], dec.configs[k, v]
                dc = np.max(np.abs(qa - qb))
                dt = np.linalg.norm(dec.poses[u, :3, 3] - dec.poses[v, :3, 3])
                assert abs(dc - dt) < params.epsilon
                assert world.segment_valid(qa, qb, params.cspace_resolution)


def test_roadmap_edges_pass_a_dense_pybullet_check(small):
    """The decomposition checks its segments in the compiled geometry model alone; every
    roadmap edge it keeps is also free in PyBullet, checked at a fifth of the resolution."""
    spec, params, _, dec, _, _ = small
    with World(spec) as world:
        n_edges = 0
        for k in range(dec.n_subspaces):
            world.set_base(int(dec.base_index[k]))
            for u, v in dec.subspace_edges(k):
                pts = world.segment_points(
                    dec.configs[k, u], dec.configs[k, v], params.cspace_resolution / 5
                )
                assert world.are_valid_bullet(pts).all()
                n_edges += 1
        assert n_edges > 50


def test_mapped_configurations_reach_their_poses(small):
    spec, _, poses, dec, _, _ = small
    with World(spec) as world:
        for k in range(dec.n_subspaces):
            nodes = dec.mapped(k)
            T = world.robot.fk_batch(dec.configs[k, nodes])
            assert np.abs(T - poses[nodes]).max() < 1e-6
            assert world.are_valid(dec.configs[k, nodes]).all()


def test_subspaces_are_connected(small):
    _, _, _, dec, _, _ = small
    for k in range(dec.n_subspaces):
        nodes = dec.mapped(k)
        root = nodes[0]
        for v in nodes[1:]:
            assert len(dec.path(k, root, v)) >= 2


def test_cache_hit_and_tampered_file_is_recomputed(small):
    spec, params, poses, dec, _, cache = small
    again, info = run_decomposition(spec, params=params, poses=poses)
    assert info["cache"] == "hit"
    assert np.array_equal(np.nan_to_num(again.configs, nan=9), np.nan_to_num(dec.configs, nan=9))
    (path,) = cache.glob("*.npz")
    data = dict(np.load(path, allow_pickle=False))
    data["configs"] = data["configs"] + 0.01
    np.savez(path, **data)
    with pytest.warns(UserWarning, match="unusable cache"):
        _, info = run_decomposition(spec, params=params, poses=poses)
    assert info["cache"] == "miss"
    loaded = Decomposition.load_npz(path)
    assert json.loads(str(np.load(path, allow_pickle=False)["params_json"]))["epsilon"] == (
        params.epsilon
    )
    assert loaded.n_subspaces == dec.n_subspaces


def test_cache_of_the_previous_format_is_recomputed(small):
    """A version-1 file (reachability inside stats_json, no subspace_reachable field) at the
    cache path is reported and recomputed, not loaded or crashed on."""
    spec, params, poses, dec, _, cache = small
    run_decomposition(spec, params=params, poses=poses)  # a valid current file at the path
    (path,) = cache.glob("*.npz")
    data = dict(np.load(path, allow_pickle=False))
    reach = data.pop("subspace_reachable").tolist()
    stats = {**json.loads(str(data["stats_json"])), "subspace_reachable": reach}
    data.update(format_version=np.array(1, dtype=np.int64), stats_json=np.array(json.dumps(stats)))
    np.savez(path, **data)
    with pytest.raises(CacheMismatch, match="format version 1"):
        Decomposition.load_npz(path)
    with pytest.warns(UserWarning, match="unusable cache.*format version 1"):
        again, info = run_decomposition(spec, params=params, poses=poses)
    assert info["cache"] == "miss" and again.equals(dec)
    assert Decomposition.load_npz(path).equals(dec)


def test_user_poses_file_is_validated(tmp_path):
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((3, 3, 3)))
    with pytest.raises(ValueError, match="shape"):
        load_user_poses(bad)
    skew = np.tile(np.eye(4), (2, 1, 1))
    skew[1, 0, 1] = 0.5
    np.save(bad, skew)
    with pytest.raises(ValueError, match="rigid"):
        load_user_poses(bad)


def test_unknown_parameter_is_named():
    spec = load_env_spec("bookshelf-ur5")
    with pytest.raises(ValueError, match="epsilonn"):
        load_hap_params(spec, {"epsilonn": 0.3})


def test_subspace_reachability_is_recorded_and_used():
    """Every subspace is checked for a motion from home; HAP never enters one that failed."""
    from hap_gym.config.agents import HAPOnlineSpec
    from hap_gym.hap.subspaces import Subspaces

    spec = load_env_spec("bookshelf-ur5")
    dec, _ = run_decomposition(spec)
    reach = dec.subspace_reachable
    assert reach.shape == (dec.n_subspaces,) and reach[0]
    assert "subspace_reachable" not in dec.stats
    seq = Subspaces(dec, HAPOnlineSpec())
    assert set(seq.active) == {k for k in range(dec.n_subspaces) if reach[k]}
    assert seq.unreachable == [k for k in range(dec.n_subspaces) if not reach[k]]


def test_edge_interpolation_shortcut_is_exact():
    """Edges whose ends have equal rotation matrices take the end's orientation instead of a
    slerp per fraction: bit-identical to the slerp (their relative rotation is exactly 0)."""
    from scipy.spatial.transform import Rotation

    from hap_gym.hap.decompose import radius_edges
    from hap_gym.hap.offline import _slerp_points

    rng = np.random.default_rng(3)
    P = grid_poses(load_env_spec("bookshelf-ur5"))
    turned = rng.random(len(P)) < 0.3
    P[turned, :3, :3] = Rotation.from_rotvec(rng.normal(0, 0.3, (turned.sum(), 3))).as_matrix()
    e = radius_edges(P[:, :3, 3], 0.09)
    rot = Rotation.from_matrix(P[:, :3, :3])
    still = (rot * Rotation.from_rotvec(np.zeros((len(P), 3)))).as_matrix()
    same = np.all(P[e[:, 0], :3, :3] == P[e[:, 1], :3, :3], axis=(1, 2))
    assert 0.2 < same.mean() < 0.9
    for s in (np.array([0.5]), np.array([1 / 3, 2 / 3])):
        ref = _slerp_points(P[e[:, 0]], P[e[:, 1]], s)
        fast = _slerp_points(P[e[:, 0]], P[e[:, 1]], s, rot[e[:, 0]], rot[e[:, 1]], still[e[:, 0]])
        assert np.array_equal(ref, fast)


def test_cache_key_ignores_online_settings_and_follows_the_scene():
    from hap_gym.hap.offline import decomposition_key

    spec = load_env_spec("bookshelf-ur5")
    params = load_hap_params(spec)
    poses = grid_poses(spec)
    key = decomposition_key(spec, poses, params, False)
    online = spec.model_copy(
        update={"motion": spec.motion.model_copy(update={"n_waypoints": 7}), "gym_id": "x/Other-v0"}
    )
    assert decomposition_key(online, poses, params, False) == key
    moved = spec.model_copy(update={"shelf": spec.shelf.model_copy(update={"front_x": 0.45})})
    assert decomposition_key(moved, poses, params, False) != key
    assert decomposition_key(spec, poses, params, True) != key
