"""Training settings (`hap-gym train --config FILE`): one validated model with the only
defaults, flags over file fields, errors naming file, line and field (or flag), and the shipped
policies' settings files equal to what their manifests' commands resolve to."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest
import yaml

from hap_gym.cli import build_parser, main
from hap_gym.config.training import TrainConfig, TrainConfigError, load_train_config
from hap_gym.util.paths import assets_dir, hyperparams_dir

ENV = "bookshelf-ur5"


def _settings(argv: list[str]) -> TrainConfig:
    args = build_parser().parse_args(["train", *argv])
    args.check(args)
    return args.settings


@pytest.mark.parametrize("policy", sorted(p.name for p in (assets_dir() / "policies").iterdir()))
def test_shipped_settings_files_are_what_the_manifests_commands_resolve_to(policy):
    """`hyperparams/<policy>.yaml` gives the settings of the shipped policy's own command (so
    retraining from the file is retraining the shipped weights), and those settings are the
    hyperparameters its manifest recorded when it was trained."""
    man = json.loads((assets_dir() / "policies" / policy / "manifest.json").read_text())
    argv = shlex.split(man["command"])[2:]  # after `hap-gym train`
    from_command = _settings(argv)
    from_file = load_train_config(hyperparams_dir() / f"{policy}.yaml")
    assert from_file == from_command
    assert _settings([man["env"], "--config", f"hyperparams/{policy}.yaml", "--out", "x"]) == (
        from_file
    )
    hyper = man["hyperparameters"]
    tuned = from_file.algo == "bc+ppo" or from_file.init is not None
    used = {  # bc+ppo's PPO phase and PPO from an init policy run with the fine_tune settings
        "bc": from_file.bc.model_dump(mode="json"),
        "ppo": from_file.ppo_settings(tuned).model_dump(mode="json"),
    }
    for phase in ("bc", "ppo"):
        if phase in hyper:
            assert hyper[phase] == used[phase]
    assert hyper["hidden"] == from_file.hidden and hyper.get("envs", 2) == from_file.envs
    assert man["settings"].get("jerk_penalty", 0.0) == from_file.jerk_penalty
    assert man["settings"].get("expert", "hap") == from_file.expert
    assert man["settings"].get("motion", "fast") == from_file.motion
    assert man["settings"].get("init") == from_file.init
    assert man["settings"].get("straight_free", 0) == from_file.straight_free
    assert man["settings"].get("motion_settings", {}) == from_file.motion_settings
    seed_paths = man.get("seed_paths", man.get("seeds"))  # the shipped manifests: "seeds"
    assert (man["algo"], man["policy"], man["tasks"], seed_paths, man["subspace_feature"]) == (
        from_file.algo,
        from_file.policy,
        from_file.tasks,
        from_file.seed_paths,
        from_file.subspace,
    )


@pytest.mark.parametrize("policy", sorted(p.name for p in (assets_dir() / "policies").iterdir()))
def test_a_shipped_policys_init_weights_ship_unchanged(policy):
    """A policy fine-tuned from other weights (`init`) reproduces only from those weights: the
    init its manifest recorded ships in the repo, with the sha256 it had when the run started
    (so replacing an init, as a retrained stage would, fails here instead of silently breaking
    the chain of commands, e.g. ppo-ur5 -> ppo-ur5-straight-stage1 -> ppo-ur5-straight)."""
    import hashlib

    man = json.loads((assets_dir() / "policies" / policy / "manifest.json").read_text())
    init = man.get("training", {}).get("init")
    assert man["settings"].get("init") == (init or {}).get("path")
    if init is None:
        return
    path = assets_dir().parent / init["path"]
    assert path.resolve().is_relative_to(assets_dir().resolve() / "policies"), init["path"]
    weights = (path / "weights.safetensors").read_bytes()
    assert hashlib.sha256(weights).hexdigest() == init["sha256"], (policy, init["path"])
    start = json.loads((path / "manifest.json").read_text())
    assert start["sha256"] == init["sha256"] and start["env"] == man["env"]


def test_defaults_live_in_the_model_and_tasks_follow_the_env():
    c = TrainConfig(env=ENV)
    assert c.tasks is None and c.resolved().tasks == 10  # envs/bookshelf-ur5.yaml's default
    assert c.bc.epochs == 20 and c.ppo.learning_rate == 3e-4
    assert c.ppo_settings(from_weights=True).clip_range == 0.1  # bc+ppo's gentler phase
    assert _settings([ENV, "--out", "x"]) == c.resolved()  # no flag: the model's defaults
    with pytest.raises(TrainConfigError, match="max_tasks"):
        TrainConfig(env=ENV, tasks=31).resolved()


def test_flags_override_the_files_fields(tmp_path):
    f = tmp_path / "mine.yaml"
    f.write_text("algo: bc+ppo\ntimesteps: 64\nbc:\n  epochs: 3\n  batch_size: 8\n")
    c = _settings([ENV, "--config", str(f), "--out", "x", "--timesteps", "128", "--epochs", "5"])
    assert (c.algo, c.timesteps, c.bc.epochs, c.bc.batch_size) == ("bc+ppo", 128, 5, 8)
    c = _settings([ENV, "--config", str(f), "--out", "x", "--lr", "0.002"])
    assert (c.bc.lr, c.fine_tune.learning_rate) == (0.002, 0.002)  # both phases of bc+ppo
    assert c.ppo.learning_rate == TrainConfig(env=ENV).ppo.learning_rate  # not this run's
    c = _settings([ENV, "--config", str(f), "--out", "x", "--algo", "ppo", "--lr", "0.002"])
    assert (c.ppo.learning_rate, c.bc.lr) == (0.002, 1e-3)


@pytest.mark.parametrize(
    ("text", "where"),
    [
        ("algo: bc\nbc:\n  epoch: 3\n", ":3: bc.epoch: unknown field (did you mean 'epochs'?)"),
        ("timesteps: 0\n", ":1: timesteps: Input should be greater than or equal to 1"),
        ("algo: bc\nppo:\n  clip_range: -1\n", ":3: ppo.clip_range: Input should be greater"),
        ("policy: mlp\n", ": policy mlp is the flat PPO baseline: use it with algo ppo"),
        ("algo: [bc\n", ":2: not valid YAML"),
        ("motion_settings:\n  fallback_max_chex: 1\n", ": motion_settings.fallback_max_chex: "),
        ("motion_settings: 3\n", ":1: motion_settings: Input should be a valid dictionary"),
    ],
)
def test_bad_fields_are_named_with_file_and_line(tmp_path, capsys, text, where):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(TrainConfigError) as e:
        load_train_config(f, {"env": ENV})
    assert f"{f}{where}" in str(e.value)
    assert main(["train", ENV, "--config", str(f), "--out", str(tmp_path / "o")]) == 2
    assert f"{f}{where}" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # checked before any work


def test_a_bad_flag_is_named_as_the_flag(tmp_path, capsys):
    f = tmp_path / "ok.yaml"
    f.write_text("bc:\n  epochs: 3\n")
    assert main(["train", ENV, "--config", str(f), "--epochs", "0", "--out", "o"]) == 2
    err = capsys.readouterr().err
    assert "--epochs: Input should be greater than or equal to 1 (bc.epochs)" in err
    assert main(["train", ENV, "--config", "no-such-settings", "--out", "o"]) == 2
    assert "no-such-settings: not found (shipped: bc-mobile" in capsys.readouterr().err


def test_the_settings_file_round_trips(tmp_path):
    """file -> model -> its dump -> the same model (what a manifest records reloads)."""
    f = tmp_path / "a.yaml"
    f.write_text("algo: dagger\ndagger:\n  iterations: 2\nsubspace: true\nseed_paths: hybrid\n")
    c = load_train_config(f, {"env": ENV})
    g = tmp_path / "b.yaml"
    g.write_text(yaml.safe_dump(c.model_dump(mode="json")))
    assert load_train_config(g) == c and c.dagger.iterations == 2 and c.subspace
    assert Path(g).read_text().count("\n") > 30  # every field written out


def test_jerk_penalty_shapes_only_the_training_reward():
    """`--jerk-penalty` sets the field; the factory's env subtracts weight x jerk / 1,000 from a
    move's reward, leaves a failed move's (no jerk) alone, and forwards the learner's masks."""
    import gymnasium as gym
    import numpy as np

    from hap_gym.training.common import JerkPenalty

    c = _settings([ENV, "--out", "x", "--algo", "ppo", "--jerk-penalty", "0.05"])
    assert c.jerk_penalty == 0.05 and _settings([ENV, "--out", "x"]).jerk_penalty == 0.0
    with pytest.raises(ValueError, match="jerk_penalty"):
        TrainConfig(env=ENV, jerk_penalty=-1.0)
    with pytest.raises(ValueError, match="jerk_penalty shapes PPO"):
        TrainConfig(env=ENV, algo="bc", jerk_penalty=0.05)

    class Moves(gym.Env):
        observation_space = gym.spaces.Discrete(1)
        action_space = gym.spaces.Discrete(1)
        jerks = [2000.0, float("nan"), 0.0]

        def reset(self, seed=None, options=None):
            return 0, {}

        def step(self, action):
            return 0, -1.0, False, False, {"segment": {"max_jerk": self.jerks.pop(0)}}

        def action_masks(self):
            return np.array([True])

    env = JerkPenalty(Moves(), 0.05)
    assert [env.step(0)[1] for _ in range(3)] == pytest.approx([-1.1, -1.0, -1.0])
    assert env.action_masks().tolist() == [True]
    with pytest.raises(ValueError, match="jerk penalty"):
        JerkPenalty(Moves(), float("nan"))


def test_the_expert_is_a_planner_imitated_by_bc_dagger_or_bc_ppo():
    """`--expert` names the planner agent that BC, DAgger and bc+ppo imitate (HAP by default);
    a learned policy, an unknown name and PPO from scratch with an expert are refused, naming
    the field."""
    assert TrainConfig(env=ENV).expert == "hap"
    c = _settings([ENV, "--out", "x", "--algo", "bc+ppo", "--expert", "robotsp"])
    assert (c.algo, c.expert) == ("bc+ppo", "robotsp")
    with pytest.raises(ValueError, match="expert: 'ppo-ur5' is a learned policy"):
        TrainConfig(env=ENV, algo="bc", expert="ppo-ur5")
    with pytest.raises(ValueError, match="expert: .*no-such-agent"):
        TrainConfig(env=ENV, algo="bc", expert="no-such-agent")
    with pytest.raises(ValueError, match="expert: 'robotsp' is imitated by bc, dagger or bc"):
        TrainConfig(env=ENV, algo="ppo", expert="robotsp")


def test_fine_tuning_in_full_mode_is_ppo_of_a_pointer_policy():
    """`--init` and `--motion` set their fields; fine-tuning from a policy is PPO of a pointer
    network, and full-mode training is PPO's: anything else is refused, naming the field."""
    c = _settings([ENV, "--out", "x", "--algo", "ppo", "--init", "assets/policies/ppo-ur5",
                   "--motion", "full"])  # fmt: skip
    assert (c.init, c.motion) == ("assets/policies/ppo-ur5", "full")
    lr = _settings([ENV, "--out", "x", "--algo", "ppo", "--init", "p", "--lr", "0.002"])
    assert (lr.fine_tune.learning_rate, lr.ppo.learning_rate) == (0.002, 3e-4)  # the phase run
    assert TrainConfig(env=ENV).motion == "fast" and TrainConfig(env=ENV).init is None
    with pytest.raises(ValueError, match="init: fine-tuning from 'p' is PPO of a pointer"):
        TrainConfig(env=ENV, algo="bc", init="p")
    with pytest.raises(ValueError, match="init: .*policy mlp"):
        TrainConfig(env=ENV, algo="ppo", policy="mlp", init="p")
    with pytest.raises(ValueError, match="motion: full trains PPO"):
        TrainConfig(env=ENV, algo="dagger", motion="full")
    with pytest.raises(ValueError, match="motion"):
        TrainConfig(env=ENV, algo="ppo", motion="slow")


def test_motion_settings_reach_every_env_of_a_run(tmp_path):
    """`motion_settings` replace fields of the env file's motion: section in the run's own env
    (validation, references) and in PPO's worker envs; a field the env's section would make
    inconsistent is refused with the env file named."""
    from hap_gym.training.train import Trainer

    budget = {"fallback_max_checks": 1234}
    c = TrainConfig(env=ENV, algo="ppo", motion="full", tasks=3, motion_settings=budget)
    t = Trainer(c, tmp_path / "run", progress=False)
    factory = t.worker_envs()
    assert factory.motion_settings == budget
    for env in (t.env, factory()):
        u = env.unwrapped
        assert u.motion_spec.fallback_max_checks == 1234 and u.motion_mode == "full"
        assert u.planner.spec is u.motion_spec
        env.close()
    assert TrainConfig(env=ENV).motion_settings == {}
    with pytest.raises(ValueError, match="motion_settings: .*distance_margin must be >= safety"):
        TrainConfig(env=ENV, motion_settings={"distance_margin": 0.001})


def test_task_mix_draws_each_training_episodes_count(tmp_path):
    """`task_mix` (`--task-mix 2,3`): PPO's worker envs are padded to the largest count and
    each reset draws its episode's count from the mix, repeatably from the reset seed; the
    run's own env (validation, references) stays at `tasks`. Other algorithms, counts over
    the env's `tasks.max_tasks` and a bad flag are refused, naming the field or flag."""
    from hap_gym.agents.base import episode_task_count
    from hap_gym.training.train import Trainer

    c = _settings([ENV, "--out", "x", "--algo", "ppo", "--tasks", "2", "--task-mix", "2,3"])
    assert c.task_mix == (2, 3) and TrainConfig(env=ENV).task_mix is None
    t = Trainer(c, tmp_path / "run", progress=False)
    assert t.env.unwrapped.max_tasks == 2
    factory = t.worker_envs()
    assert factory.task_mix == (2, 3)

    def counts_of(seed: int) -> list[int]:
        env = factory()
        try:
            assert env.unwrapped.max_tasks == 3
            first = env.reset(seed=seed)[0]
            obs = [first] + [env.reset()[0] for _ in range(11)]
            return [episode_task_count(o["task_status"]) for o in obs]
        finally:
            env.close()

    a = counts_of(7)
    assert set(a) == {2, 3}  # both counts, 12 draws (a fixed draw would give one)
    assert counts_of(7) == a  # repeatable from the seed
    assert counts_of(8) != a  # and the seed matters
    t.env.close()
    with pytest.raises(ValueError, match="task_mix draws PPO's"):
        TrainConfig(env=ENV, algo="bc", task_mix=(5, 10))
    with pytest.raises(ValueError, match="task_mix: every count must be >= 1"):
        TrainConfig(env=ENV, algo="ppo", task_mix=(0, 10))
    with pytest.raises(TrainConfigError, match="task_mix: 31 is above the env's tasks.max_tasks"):
        TrainConfig(env=ENV, algo="ppo", task_mix=(10, 31)).resolved()
    with pytest.raises(SystemExit):
        _settings([ENV, "--out", "x", "--algo", "ppo", "--task-mix", "5,x"])


def test_manifest_records_the_code_version_at_the_start(tmp_path, monkeypatch):
    """The manifest's `code_version` is the checkout's when the run started, not when it saved:
    a commit during a 30-minute run must not be credited with its weights."""
    import hap_gym.learning.checkpoint as checkpoint
    from hap_gym.training.train import Trainer

    monkeypatch.setattr(checkpoint, "code_version", lambda: "git:start")
    t = Trainer(TrainConfig(env=ENV, algo="ppo", tasks=2), tmp_path / "run", progress=False)
    try:
        monkeypatch.setattr(checkpoint, "code_version", lambda: "git:later")
        t.reference = {"agents": {}}
        hyper = {"ppo": {"mlp_net_arch": [8]}}
        assert t.manifest("pointer", hyper, {})["code_version"] == "git:start"
    finally:
        t.env.close()


def test_manifest_records_the_float_path(tmp_path, monkeypatch):
    """The manifest records what picks the CPU code paths of the run's arithmetic: torch's
    version and kernel capability, the pinning variables as set when the run started, the CPU.
    (A stand-in variable: setting MKL's own here could change this process's later MKL calls.)"""
    import torch

    import hap_gym.learning.checkpoint as checkpoint
    from hap_gym.training.train import Trainer

    monkeypatch.setattr(checkpoint, "FLOAT_PATH_VARIABLES", ("HAP_GYM_T_PATH", "HAP_GYM_T_UNSET"))
    monkeypatch.setenv("HAP_GYM_T_PATH", "AVX2")
    monkeypatch.delenv("HAP_GYM_T_UNSET", raising=False)
    t = Trainer(TrainConfig(env=ENV, algo="ppo", tasks=2), tmp_path / "run", progress=False)
    try:
        monkeypatch.setenv("HAP_GYM_T_PATH", "COMPATIBLE")  # set after the start: not the run's
        t.reference = {"agents": {}}
        got = t.manifest("pointer", {"ppo": {"mlp_net_arch": [8]}}, {})["float_path"]
    finally:
        t.env.close()
    assert got["variables"] == {"HAP_GYM_T_PATH": "AVX2", "HAP_GYM_T_UNSET": None}
    assert got["pin"] == "host"  # the suite trains on the host's path (conftest)
    assert got["numba_cpu_name"] and isinstance(got["numpy_dispatch_on"], list)
    import numpy

    assert got["packages"]["numpy"] == numpy.__version__
    assert got["packages"]["torch"] == torch.__version__
    assert got["torch"] == torch.__version__
    assert got["aten_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert got["cpu"] and got["cpu"] == checkpoint.float_path()["cpu"]
    assert checkpoint.FLOAT_PATH_VARIABLES[0] in checkpoint.float_path()["variables"]
    json.dumps(got)  # it goes into manifest.json
