"""Minari datasets of the expert: written, read back (episodes, reference scores, the env),
trained on (BC from `minari:ID`) and the policy evaluated."""

from __future__ import annotations

import numpy as np
import pytest

minari = pytest.importorskip("minari")
pytest.importorskip("torch")

import hap_gym  # noqa: E402
from hap_gym.agents import make as make_agent  # noqa: E402
from hap_gym.runner import run_episode  # noqa: E402
from hap_gym.training.minari_io import check_dataset_id, dataset_id, write_minari  # noqa: E402

ENV, TASKS, SEED = "bookshelf-ur5", 2, 0


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    path = tmp_path_factory.mktemp("minari")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MINARI_DATASETS_PATH", str(path))
        name = dataset_id(ENV, "hap", "fast")
        with _quiet():  # Minari warns about metadata it recommends (emails, permalinks)
            ds = write_minari(name, ENV, "hap", 2, TASKS, SEED, "fast", progress=False)
        yield name, ds


class _quiet:
    def __enter__(self):
        import warnings

        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter("ignore")

    def __exit__(self, *exc):
        self._w.__exit__(*exc)


def test_the_dataset_holds_the_experts_episodes_and_the_reference_scores(store):
    name, ds = store
    assert name == "hap_gym/bookshelf-ur5/hap-fast-v0" and ds.total_episodes == 2
    env = hap_gym.make_env(ENV, num_tasks=TASKS, motion="fast")
    try:
        runs = {}
        for a in ("hap", "random"):  # one agent over the episodes, as the writer runs them
            agent = make_agent(a, env)
            runs[a] = [run_episode(env, agent, SEED + e) for e in range(2)]
    finally:
        env.close()
    loaded = minari.load_dataset(name)
    episodes = list(loaded.iterate_episodes())
    for ep, rec in zip(episodes, runs["hap"], strict=True):
        assert len(ep.rewards) == rec.steps  # one action per step, one more observation
        assert len(ep.observations["q"]) == rec.steps + 1
        assert ep.rewards.sum() == pytest.approx(rec.episode_return, abs=1e-9)
        assert bool(ep.terminations[-1]) == rec.terminated
        tasks = [int(t) for t in ep.actions["task"]]
        assert tasks == [s["task"] if s["task"] >= 0 else TASKS for s in rec.segments]
    meta = loaded.storage.metadata
    assert meta["ref_max_score"] == pytest.approx(np.mean([r.episode_return for r in runs["hap"]]))
    assert meta["ref_min_score"] == pytest.approx(
        np.mean([r.episode_return for r in runs["random"]])
    )
    norm = minari.get_normalized_score(loaded, np.array([meta["ref_max_score"]]))
    assert norm[0] == pytest.approx(1.0)
    env2 = loaded.recover_environment()
    try:
        u = env2.unwrapped
        assert u.env_spec.name == ENV and u.num_tasks == TASKS and u.motion_mode == "fast"
    finally:
        env2.close()


def test_bc_learns_from_the_minari_dataset_and_its_policy_acts(store, tmp_path):
    from hap_gym.config.training import TrainConfig
    from hap_gym.training.train import train

    name, _ = store
    cfg = TrainConfig(
        env=ENV, algo="bc", tasks=TASKS, dataset=f"minari:{name}", eval_episodes=1,
        bc={"epochs": 1}, seed_paths="straight",
    )  # fmt: skip
    out = train(cfg, tmp_path / "bc", progress=False)
    import json

    man = json.loads((out / "manifest.json").read_text())
    assert man["settings"]["dataset"] == f"minari:{name}"
    assert man["hyperparameters"]["dataset_rows"] == sum(
        len(ep.rewards) for ep in minari.load_dataset(name).iterate_episodes()
    )
    env = hap_gym.make_env(ENV, num_tasks=TASKS, motion="fast")
    try:
        rec = run_episode(env, make_agent(f"policy:{out}", env), 7)
        assert rec.terminated or rec.truncated
        assert np.isfinite(rec.episode_return) and rec.steps >= 1
    finally:
        env.close()


def test_dataset_ids_are_checked():
    assert check_dataset_id("hap_gym/bookshelf-ur5/hap-full-v0")
    for bad in ("hap-fast-v0", "hap_gym/bookshelf-ur5/hap-fast", "other/bookshelf-ur5/hap-v0"):
        with pytest.raises(ValueError, match="hap_gym/<env>/<name>-v<version>"):
            check_dataset_id(bad)
