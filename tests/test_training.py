"""Training on the real env (3 tasks, fast mode): check_env on the wrapped envs, BC from the HAP
expert, the policy agent, and `hap-gym train` resuming from its checkpoint."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("sb3_contrib")

from hap_gym.agents import make as make_agent  # noqa: E402
from hap_gym.config.agents import load_agent_config  # noqa: E402
from hap_gym.config.training import BCSpec  # noqa: E402
from hap_gym.learning.checkpoint import env_shape, save_policy  # noqa: E402
from hap_gym.learning.features import feature_spec_for  # noqa: E402
from hap_gym.learning.networks import PointerNet  # noqa: E402
from hap_gym.runner import run_episode  # noqa: E402
from hap_gym.training.common import (  # noqa: E402
    VALIDATION_SEEDS,
    NoIdleHome,
    learner_env,
    train_seed,
)
from hap_gym.training.dataset import Dataset, collect  # noqa: E402
from hap_gym.training.imitation import agreement, bc_train  # noqa: E402

ENV = "bookshelf-ur5"
HAP_ONLINE = load_agent_config("hap").online  # the expert's: its subspaces are the features'


@pytest.fixture(scope="module")
def env():
    e = learner_env(ENV, 3, motion="fast")
    yield e
    e.close()


@pytest.fixture(scope="module")
def data(env):
    return collect(env, make_agent("hap", env), [train_seed(0, i) for i in range(24)], HAP_ONLINE)


def test_wrapped_envs_pass_gymnasium_and_sb3_check_env():
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    e = learner_env(ENV, 2, motion="fast", subspace=HAP_ONLINE, discrete=True)
    try:
        gym_check(e, skip_render_check=True)
        sb3_check(NoIdleHome(e), warn=False)
        obs, _ = e.reset(seed=5)
        assert "candidate_subspace" in obs and obs["candidate_subspace"].ndim == 1
    finally:
        e.close()


def test_bc_drives_loss_down_and_agrees_with_expert_on_held_out_episodes(env, data, tmp_path):
    data.save_npz(tmp_path / "d.npz")
    data = Dataset.load_npz(tmp_path / "d.npz")  # the .npz round trip (no pickle)
    held = collect(env, make_agent("hap", env), list(VALIDATION_SEEDS[:4]), HAP_ONLINE)
    torch.manual_seed(0)
    net = PointerNet(feature_spec_for(env, subspace=True), hidden=32)
    before = agreement(net, held)
    _, losses = bc_train(net, data, BCSpec(epochs=20, batch_size=16, lr=3e-3), seed=0)
    assert losses[-1] < 0.5 * losses[0]
    rate = agreement(net, held)
    assert rate >= 0.7, f"agreement with the expert on held-out states {rate:.2f} (before {before})"


def test_policy_agent_from_a_directory_acts_and_seeds_along_the_roadmap(env, data, tmp_path):
    torch.manual_seed(0)
    net = PointerNet(feature_spec_for(env, subspace=True), hidden=32)
    bc_train(net, data, BCSpec(epochs=6), seed=0)
    man = {"env": ENV, "policy": "pointer", "net": net.config(), "env_shape": env_shape(env)}
    save_policy(tmp_path / "pol", net.state_dict(), man)
    agent = make_agent(f"policy:{tmp_path / 'pol'}", env)
    ep = run_episode(env, agent, VALIDATION_SEEDS[0])
    m = ep.metrics
    assert m["tasks"] == 3 and m["tasks_done"] + m["tasks_failed"] == 3
    assert len(ep.decision_times_s) == ep.steps and min(ep.decision_times_s) > 0
    assert 0 < ep.sequencing_time_s <= sum(ep.decision_times_s)  # its inference, within acts
    assert ep.subspaces_used == 0 and (ep.task_subspaces == -1).all()  # a policy has no plan
    obs, _ = env.reset(seed=VALIDATION_SEEDS[1])
    agent.reset(obs, {})
    seeded = 0
    done = False
    while not done:
        a = agent.act(obs, {})
        seeded += a["seed_length"] > 0
        obs, _, term, trunc, _ = env.step(a)
        done = term or trunc
    straight = make_agent(f"policy:{tmp_path / 'pol'}", env)
    straight.seed_paths = "straight"
    obs, _ = env.reset(seed=VALIDATION_SEEDS[1])
    assert straight.act(obs, {})["seed_length"] == 0
    assert seeded >= 1  # a learned agent moving inside a subspace follows the roadmap
    other = {**man, "env": "bookshelf-sawyer"}
    save_policy(tmp_path / "other", net.state_dict(), other)
    with pytest.raises(ValueError, match="trained on env 'bookshelf-sawyer'"):
        make_agent(f"policy:{tmp_path / 'other'}", env)


def test_train_ppo_resumes_from_its_checkpoint(tmp_path, capsys):
    """`train --config FILE` with a flag over one of its fields: the manifest records the
    resolved settings (the file's fields, the flag's value, the defaults), which reload as the
    same model; a rerun with more steps resumes from the checkpoint."""
    from hap_gym.cli import main
    from hap_gym.config.training import load_train_config

    out = tmp_path / "ppo"
    f = tmp_path / "ppo.yaml"
    f.write_text(
        "algo: ppo\ntasks: 2\nenvs: 1\neval_episodes: 1\ncheckpoint_every: 128\n"
        "timesteps: 4096\nppo:\n  n_epochs: 2\n"
    )
    common = ["train", ENV, "--config", str(f), "--no-progress", "--out", str(out)]
    assert main([*common, "--timesteps", "128"]) == 0
    first = json.loads((out / "manifest.json").read_text())
    assert first["training"]["timesteps_done"] == 128
    settings = load_train_config(f, {"env": ENV, "timesteps": 128})
    assert first["settings"] == settings.model_dump(mode="json")
    assert load_train_config(None, first["settings"]) == settings
    assert first["settings"]["ppo"]["n_epochs"] == 2 == first["hyperparameters"]["ppo"]["n_epochs"]
    assert first["settings"]["bc"]["epochs"] == 20  # a default the file left out
    assert (out / "checkpoints" / "ppo-000000128" / "optimizer.safetensors").is_file()
    capsys.readouterr()
    assert main([*common, "--timesteps", "256"]) == 0
    err = capsys.readouterr().err
    assert "resumed from" in err and "ppo-000000128" in err
    man = json.loads((out / "manifest.json").read_text())
    assert man["training"]["timesteps_done"] == 256
    assert man["command"].startswith("hap-gym ") and man["code_version"]
    rows = (out / "curve.csv").read_text().splitlines()
    assert rows[0].startswith("phase,x,mean_return") and len(rows) >= 4
    assert (out / "curve.png").stat().st_size > 0
    assert set(man["evaluation"]["reference"]) == {"hap", "greedy", "random"}
    assert np.isfinite(man["evaluation"]["validation"]["mean_return"])


@pytest.mark.parametrize("mix", [[], ["--task-mix", "1,3"]], ids=["tasks", "task-mix"])
def test_ppo_training_is_bit_reproducible(tmp_path, mix):
    """The same `hap-gym train --algo ppo` command twice (two subprocess envs) gives the same
    weights: every draw is seeded (with `--task-mix`, each worker's episode counts too), and
    the update runs on one torch thread."""
    from hap_gym.cli import main

    sums = []
    for run in ("a", "b"):
        out = tmp_path / run
        argv = [
            "train", ENV, "--algo", "ppo", "--tasks", "2", "--envs", "2", "--eval-episodes", "1",
            "--no-progress", "--out", str(out), "--timesteps", "256", *mix,
        ]  # fmt: skip
        assert main(argv) == 0
        manifest = json.loads((out / "manifest.json").read_text())
        sums.append(manifest["sha256"])
    assert sums[0] == sums[1]
    assert manifest["settings"]["task_mix"] == ([1, 3] if mix else None)


def test_shipped_policy_is_an_agent_in_compare_and_traces(tmp_path, capsys):
    from hap_gym.cli import main

    rrd = tmp_path / "cmp.rrd"
    argv = [
        "compare", ENV, "--agents", "greedy,bc-ur5,policy:assets/policies/bc-ur5", "--episodes",
        "1", "--tasks", "2", "--motion", "fast", "--rrd", str(rrd), "--json",
    ]  # fmt: skip
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    for name in ("bc-ur5", "policy:assets/policies/bc-ur5"):
        assert out["agents"][name]["episodes"] == 1
    assert rrd.stat().st_size > 0
    man = json.loads(open("assets/policies/bc-ur5/manifest.json").read())
    assert man["command"].startswith("hap-gym train bookshelf-ur5 ")
    assert man["algo"] == "bc" and man["settings"]["algo"] == "bc"


def test_bench_policies_json_shape(capsys):
    from hap_gym.cli import main

    argv = [
        "bench", "policies", ENV, "--agents", "greedy,bc-ur5", "--episodes", "1", "--tasks", "2",
        "--seed", "2000000", "--motion", "fast", "--json",
    ]  # fmt: skip
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"env", "episodes", "tasks", "seed", "motion", "agents"} <= set(out)
    for name in ("greedy", "bc-ur5"):
        m = out["agents"][name]
        assert set(m) >= {
            "mean_return", "success_rate", "exec_time_per_task_s", "max_jerk_mean",
            "decision_time_ms",
        }  # fmt: skip
        assert m["decision_time_ms"] > 0


def test_masks_from_observations_match_the_workers_masks():
    """`ObsActionMasks` answers get_action_masks from the observations; through steps, homes
    and auto-resets its masks equal those the envs compute (the learner's `NoIdleHome`)."""
    from sb3_contrib.common.maskable.utils import get_action_masks

    from hap_gym.training.common import EnvFactory
    from hap_gym.training.ppo import make_vec_env

    vec = make_vec_env(EnvFactory(ENV, 2, None, "fast", None), 2, seed=3, subprocess=False)
    rng = np.random.default_rng(0)
    try:
        vec.reset()
        resets = idle_masked = 0
        for _ in range(30):
            ours = get_action_masks(vec)
            idle_masked += int((~ours[:, -1]).sum())
            theirs = np.stack(vec.venv.venv.env_method("action_masks"))
            np.testing.assert_array_equal(ours, theirs)
            acts = [rng.choice(np.flatnonzero(m)) for m in ours]
            _, _, done, _ = vec.step(np.array(acts))
            resets += int(done.sum())
        assert resets >= 2 and idle_masked >= 2  # home is masked at home (after each reset)
    finally:
        vec.close()


def test_bench_train_reports_learner_and_env_only_rates():
    from hap_gym.training.bench import bench_train

    out = bench_train(ENV, "pointer", 2, 256, tasks=2, seed=0, update_threads=1)
    assert out["timesteps"] >= 256 and out["env_steps_per_s"] > 0
    assert out["env_only_steps_per_s"] > 0 and out["init"] is None
    tuned = bench_train(ENV, "pointer", 1, 128, tasks=2, init="assets/policies/bc-ur5")
    assert tuned["init"] == "assets/policies/bc-ur5" and tuned["ppo"]["clip_range"] == 0.1
    with pytest.raises(ValueError, match="only a pointer policy"):
        bench_train(ENV, "mlp", 1, 128, tasks=2, init="assets/policies/bc-ur5")


def test_every_shipped_policy_agent_loads_its_weights():
    """Each `kind: policy` agent file points at a policy directory whose weights match its
    manifest's sha256 and fit the network the manifest describes (no env needed)."""
    from hap_gym.config.agents import agent_file, load_agent_config
    from hap_gym.learning.checkpoint import load_policy
    from hap_gym.util.paths import agents_dir, data_root

    shipped = {}
    for f in sorted(agents_dir().glob("*.yaml")):
        cfg = load_agent_config(f.stem)
        if cfg.kind == "policy":
            shipped[f.stem] = cfg
    assert {"bc-ur5", "bc-ur5-hybrid", "bc-sawyer", "bc-ur5-mobile", "ppo-ur5"} <= set(shipped)
    for name, cfg in shipped.items():
        state, man = load_policy(data_root() / cfg.path)
        net = PointerNet.from_config(man["net"])
        net.load_state_dict(state, strict=True)
        assert man["command"].startswith(f"hap-gym train {man['env']} "), name
        assert agent_file(name).is_file()


def test_bc_imitates_the_expert_its_settings_name(env, tmp_path, capsys):
    """`train --algo bc --expert greedy` labels its dataset with greedy's actions (the same rows
    as collecting greedy on the run's seeds, not HAP's) and records the expert; a rerun into the
    same folder with another expert refuses the dataset instead of training on it."""
    from hap_gym.cli import main

    out = tmp_path / "bc-greedy"
    common = ["train", ENV, "--algo", "bc", "--tasks", "3", "--timesteps", "12", "--epochs", "1"]
    common += ["--eval-episodes", "1", "--no-progress", "--out", str(out)]
    assert main([*common, "--expert", "greedy"]) == 0
    data = Dataset.load_npz(out / "dataset.npz")
    assert data.meta["expert"] == "greedy"
    man = json.loads((out / "manifest.json").read_text())
    assert man["settings"]["expert"] == "greedy"
    seeds = data.meta["seeds"]
    greedy = collect(env, make_agent("greedy", env), seeds, HAP_ONLINE, max_steps=12)
    hap = collect(env, make_agent("hap", env), seeds, HAP_ONLINE, max_steps=12)
    np.testing.assert_array_equal(data.expert, greedy.expert)
    assert len(hap.expert) != len(greedy.expert) or (hap.expert != greedy.expert).any()
    capsys.readouterr()
    assert main([*common, "--expert", "hap"]) != 0
    err = capsys.readouterr().err
    assert "a dataset of expert 'greedy'" in err and "this run's expert is 'hap'" in err


def test_move_kinds_classify_each_move_by_its_ends():
    """A tour home -> subspace 0 -> 0 -> (failed) -> subspace 1 -> unmapped -> home: each move gets
    its kind from where it started and ended (a failed move stays where it was and is counted
    apart), and the jerk shares and means come from the successful moves only."""
    from hap_gym.training.bench import MOVE_KINDS, move_kinds

    def seg(ok, jerk, length=1.0, t=0.5, source="optimizer"):
        return {"success": ok, "max_jerk": jerk if ok else float("nan"), "path_length": length,
                "exec_time_s": t if ok else 0.0, "source": source}  # fmt: skip

    K = 3  # "no subspace"
    segs = [seg(True, 100.0), seg(True, 300.0), seg(False, 0.0), seg(True, 500.0),
            seg(True, 0.0, source="straight"), seg(True, 50.0, 2.0, 1.0)]  # fmt: skip
    ends = [0, 0, 0, 1, K, -1]
    out = move_kinds([segs], [ends], K)
    assert out["home->task"]["moves"] == 1 and out["home->task"]["max_jerk_mean"] == 100.0
    same = out["task->task same subspace"]
    assert (same["moves"], same["max_jerk_mean"], out["failed"]["moves"]) == (1, 300.0, 1)
    other = out["task->task other"]  # 0 -> 1 and 1 -> unmapped
    assert (other["moves"], other["max_jerk_mean"], other["max_jerk_median"]) == (2, 250.0, 250.0)
    assert (other["straight_share"], other["bent_max_jerk_mean"]) == (0.5, 500.0)  # 1 -> unmapped
    assert (same["straight_share"], same["bent_max_jerk_median"]) == (0.0, 300.0)
    home = out["task->home"]
    assert (home["moves"], home["path_length_mean"], home["exec_time_mean_s"]) == (1, 2.0, 1.0)
    assert out["home->home"]["moves"] == 0 and out["home->home"]["max_jerk_mean"] is None
    assert sum(out[k]["jerk_share"] for k in MOVE_KINDS) == pytest.approx(1.0)
    assert other["jerk_share"] == pytest.approx(500.0 / 950.0)
    with pytest.raises(ValueError, match="6 segments but 5 end labels"):
        move_kinds([segs], [ends[:5]], K)
    assert "node_distance_mean" not in same
    near = move_kinds([segs], [ends], K, [[0.1, 0.3, 0.3, 0.2, 2.0, 0.0]])
    assert near["task->task same subspace"]["node_distance_mean"] == pytest.approx(0.3)
    assert near["task->task other"]["node_distance_mean"] == pytest.approx(1.1)


def test_bench_policies_moves_hap_never_crosses_subspaces(capsys):
    """`bench policies --moves`: HAP's tour (its subspaces meet only at home) has no move from
    one subspace straight to another, each episode leaves and reaches home, and the failed
    moves are the episodes' failed segments."""
    from hap_gym.cli import main

    argv = [
        "bench", "policies", ENV, "--agents", "hap", "--episodes", "2", "--tasks", "4",
        "--seed", "2000000", "--motion", "fast", "--moves", "--json",
    ]  # fmt: skip
    assert main(argv) == 0
    m = json.loads(capsys.readouterr().out)["agents"]["hap"]
    kinds = m["moves"]
    assert kinds["task->task other"]["moves"] == 0
    assert kinds["home->task"]["moves"] >= 2 and kinds["task->home"]["moves"] >= 2
    assert kinds["failed"]["moves"] == m["failed_segments"]
    # HAP's goals are its subspaces' mapped configurations: within the match threshold (0.7)
    assert kinds["task->task same subspace"]["node_distance_mean"] < 0.7


def test_ppo_fine_tunes_from_the_init_policys_weights(tmp_path, capsys):
    """`--init DIR` starts PPO from a shipped policy's weights with the `fine_tune` settings:
    the first validation point is that policy's own return on the validation seed, the weights
    after one gentle update stay within a hair of it, and the manifest names the init policy
    and its sha256. An init of another network is refused, naming `init`; `--motion full`
    builds full-mode validation and worker envs."""
    from hap_gym.agents.policy import PolicyAgent
    from hap_gym.cli import main
    from hap_gym.config.training import TrainConfig, TrainConfigError
    from hap_gym.learning.checkpoint import load_policy
    from hap_gym.learning.inference import LoadedPolicy
    from hap_gym.training.train import Trainer
    from hap_gym.util.paths import assets_dir

    init = assets_dir() / "policies" / "ppo-ur5"
    out = tmp_path / "ft"
    argv = [
        "train", ENV, "--algo", "ppo", "--init", str(init), "--tasks", "2", "--envs", "1",
        "--eval-episodes", "1", "--checkpoint-every", "128", "--timesteps", "128",
        "--no-progress", "--out", str(out),
    ]  # fmt: skip
    assert main(argv) == 0
    man = json.loads((out / "manifest.json").read_text())
    start_state, start_man = load_policy(init)
    assert man["training"]["init"] == {"path": str(init), "sha256": start_man["sha256"]}
    assert man["hyperparameters"]["ppo"]["clip_range"] == 0.1  # fine_tune, not ppo's 0.2
    e2 = learner_env(ENV, 2, motion="fast")
    try:
        agent = PolicyAgent(LoadedPolicy.from_dir(init, e2), e2, "init", seed_paths="straight")
        want = run_episode(e2, agent, VALIDATION_SEEDS[0]).episode_return
    finally:
        e2.close()
    first = (out / "curve.csv").read_text().splitlines()[1].split(",")
    assert first[:2] == ["ppo", "0"] and float(first[2]) == pytest.approx(want, abs=1e-9)
    tuned, _ = load_policy(out)
    drift = max(float((tuned[k] - start_state[k]).abs().max()) for k in start_state)
    assert 0 < drift < 0.02  # moved, by fine-tuning steps (fresh weights differ by ~0.1-1)
    with pytest.raises(TrainConfigError, match="init: .* not this run's pointer network"):
        Trainer(
            TrainConfig(env=ENV, algo="ppo", init=str(init), hidden=16, tasks=2), tmp_path / "x"
        )._init_policy()
    sawyer = str(assets_dir() / "policies" / "ppo-sawyer")
    other = [*argv[:5], sawyer, *argv[6:-1], str(tmp_path / "o")]
    capsys.readouterr()
    assert main(other) == 2  # refused before any episode: no reference file is written
    assert "init: policy " in capsys.readouterr().err
    assert not (tmp_path / "o" / "reference.json").exists()
    full = Trainer(TrainConfig(env=ENV, algo="ppo", motion="full", tasks=2), tmp_path / "f")
    try:
        assert full.env.unwrapped.motion_mode == "full" and full.worker_envs().motion == "full"
    finally:
        full.env.close()


def test_ppo_fine_tunes_with_the_straight_line_feature_from_a_policy_without_it(tmp_path):
    """`--init ppo-ur5 --straight-free M`: the init policy gains the feature with a zero weight
    column, so the first validation point is still `ppo-ur5`'s own return; the tuned policy
    reads the feature (its column moved off zero) and, loaded as an agent in a raw env,
    computes the feature itself: the same return there as in the wrapped env."""
    from hap_gym.agents.policy import PolicyAgent
    from hap_gym.cli import main
    from hap_gym.learning.checkpoint import load_policy
    from hap_gym.learning.inference import LoadedPolicy
    from hap_gym.util.paths import assets_dir

    init = assets_dir() / "policies" / "ppo-ur5"
    out = tmp_path / "sf"
    argv = [
        "train", ENV, "--algo", "ppo", "--init", str(init), "--straight-free", "8", "--tasks",
        "2", "--envs", "1", "--eval-episodes", "1", "--checkpoint-every", "128", "--timesteps",
        "128", "--no-progress", "--out", str(out),
    ]  # fmt: skip
    assert main(argv) == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["straight_free_feature"] == 8 and man["net"]["features"]["straight_free"] == 8
    raw = learner_env(ENV, 2, motion="fast")
    wrapped = learner_env(ENV, 2, motion="fast", straight_free=8)
    try:
        base = PolicyAgent(LoadedPolicy.from_dir(init, raw), raw, "init", seed_paths="straight")
        want = run_episode(raw, base, VALIDATION_SEEDS[0]).episode_return
        first = (out / "curve.csv").read_text().splitlines()[1].split(",")
        assert first[:2] == ["ppo", "0"] and float(first[2]) == pytest.approx(want, abs=1e-9)
        tuned, _ = load_policy(out)
        assert float(tuned["enc_slot.weight"][:, -1].abs().max()) > 0
        returns = []
        for e in (raw, wrapped):
            agent = PolicyAgent(LoadedPolicy.from_dir(out, e), e, "sf", seed_paths="straight")
            returns.append(run_episode(e, agent, VALIDATION_SEEDS[1]).episode_return)
        assert returns[0] == pytest.approx(returns[1], abs=1e-9)
    finally:
        raw.close()
        wrapped.close()
