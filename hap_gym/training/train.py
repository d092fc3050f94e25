"""`hap-gym train ENV`: BC, DAgger, PPO or BC then PPO, into a policy directory.

`Trainer(config, out)` runs one training with the settings of a `config.training.TrainConfig`
(from a settings file, the CLI's flags, or Python with the model's defaults). `out` becomes a
policy directory (`policy:DIR`): `weights.safetensors` + `manifest.json` (env, policy kind,
network, hyperparameters, the resolved settings and the command, the code version, the
validation figures), with `checkpoints/` (periodic, each with its optimizer state; a rerun of the
same command resumes from the latest), `curve.csv` / `curve.png` (mean return on the validation
seeds, with HAP's, greedy's and random's as reference lines), `reference.json`, the dataset
(`dataset.npz`, BC/DAgger) and `tb/` (TensorBoard, if installed).

`timesteps` counts env steps: PPO's training steps; BC's expert dataset size; DAgger's total
over its iterations. For `bc+ppo`, `bc_timesteps` sizes the BC dataset and `timesteps` the PPO
phase. Training episodes use the seeds of `common.train_seed`; validation `VALIDATION_SEEDS`.
"""

from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from hap_gym.config.training import TrainConfig, TrainConfigError

CHECKPOINTS = "checkpoints"
ONLINE_FROM = "hap"  # the agent file whose online settings label subspaces (features, seeds)


def train(
    config: TrainConfig, out: str | Path, command: str | None = None, progress: bool = True
) -> Path:
    """Train with `config` into the policy directory `out` (resumed if it holds checkpoints of
    the same run); returns `out`. One torch thread, seeded by `config.seed`."""
    import torch

    torch.set_num_threads(1)
    torch.manual_seed(config.seed)
    trainer = Trainer(config, out, command=command, progress=progress)
    trainer.run()
    return trainer.out


class Trainer:
    """One training run (resumable: its state is the latest checkpoint on disk). `config`'s
    `tasks` None is resolved to the env's `tasks.default_tasks`; `command` is recorded in the
    manifest beside the resolved settings."""

    def __init__(
        self,
        config: TrainConfig,
        out: str | Path,
        command: str | None = None,
        progress: bool = True,
    ) -> None:
        from hap_gym.learning.features import feature_spec_for
        from hap_gym.learning.networks import PointerNet
        from hap_gym.training.common import learner_env

        self.config = c = config.resolved()
        self.command, self.progress = command, progress
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        from hap_gym.config.agents import load_agent_config

        self.env = learner_env(
            c.env, c.tasks, motion=c.motion, straight_free=c.straight_free,
            motion_settings=c.motion_settings,
        )  # fmt: skip
        # the expert's online settings: its subspaces are the feature's and the roadmap seeds'
        self.online = load_agent_config(ONLINE_FROM).online
        self.spec = feature_spec_for(self.env, subspace=c.subspace, straight_free=c.straight_free)
        self.net = PointerNet(self.spec, hidden=c.hidden) if c.policy == "pointer" else None
        self.curve_path = self.out / "curve.csv"
        self.tb = _tb_writer(self.out / "tb")
        self.evaluation: dict[str, Any] = {}
        from hap_gym.learning.checkpoint import code_version, float_path

        # the code that runs is the checkout's at the start: a commit made while a long run
        # trains must not be recorded as its version
        self.code_version = code_version()
        self.float_path = float_path()

    def log(self, msg: str) -> None:
        print(f"[train] {msg}", file=sys.stderr, flush=True)

    # --- orchestration ----------------------------------------------------------------------
    def run(self) -> None:
        a = self.config
        if a.init is not None:
            self._init_policy()  # a wrong init fails now, not after the reference episodes
        self.reference = self._reference()
        if a.algo == "bc":
            self._bc(a.timesteps)
        elif a.algo == "dagger":
            self._dagger()
        elif a.algo == "ppo":
            self._ppo(a.timesteps, init=None if a.init is None else "policy")
        else:
            self._bc(a.bc_timesteps)
            self._ppo(a.timesteps, init="bc")
        self._plot()
        self.log(f"policy -> {self.out} (use it as policy:{self.out})")

    # --- references and evaluation ----------------------------------------------------------
    def _reference(self) -> dict[str, Any]:
        """HAP's, greedy's and random's validation figures (computed once per out dir)."""
        from hap_gym.agents import make as make_agent
        from hap_gym.runner import run_episode, summarize
        from hap_gym.training.common import VALIDATION_SEEDS

        path = self.out / "reference.json"
        seeds = list(VALIDATION_SEEDS[: self.config.eval_episodes])
        if path.is_file():
            ref = json.loads(path.read_text())
            same = ref.get("seeds") == seeds and ref.get("tasks") == self.config.tasks
            same = same and ref.get("motion_settings", {}) == self.config.motion_settings
            if same and ref.get("motion", "fast") == self.config.motion:
                return ref
        self.log(f"reference agents on validation seeds {seeds}")
        agents = {}
        for name in ("hap", "greedy", "random"):
            agent = make_agent(name, self.env)
            agents[name] = summarize([run_episode(self.env, agent, s) for s in seeds])
        ref = {"seeds": seeds, "tasks": self.config.tasks, "motion": self.config.motion}
        if self.config.motion_settings:
            ref["motion_settings"] = dict(self.config.motion_settings)
        ref["agents"] = agents
        path.write_text(json.dumps(ref, indent=2) + "\n")
        return ref

    def evaluate(self, module, kind: str) -> dict[str, Any]:
        from hap_gym.agents.policy import PolicyAgent
        from hap_gym.learning.inference import LoadedPolicy
        from hap_gym.runner import run_episode, summarize
        from hap_gym.training.common import VALIDATION_SEEDS

        man = {"policy": kind}
        policy = LoadedPolicy(module, man, self.env, "training")
        agent = PolicyAgent(policy, self.env, "learner", seed_paths="straight")
        seeds = VALIDATION_SEEDS[: self.config.eval_episodes]
        s = summarize([run_episode(self.env, agent, sd) for sd in seeds])
        module.train(False)
        return s

    def curve_point(self, phase: str, x: int, figures: dict[str, Any], loss=None) -> None:
        new = not self.curve_path.is_file()
        with self.curve_path.open("a", newline="") as f:
            w = csv.writer(f)
            if new:
                w.writerow(["phase", "x", "mean_return", "success_rate", "loss", "time"])
            w.writerow(
                [
                    phase,
                    x,
                    figures["mean_return"],
                    figures["success_rate"],
                    "" if loss is None else loss,
                    time.time(),
                ]
            )
        if self.tb is not None:
            self.tb.add_scalar(f"{phase}/val_mean_return", figures["mean_return"], x)
            self.tb.add_scalar(f"{phase}/val_success_rate", figures["success_rate"], x)
        self.log(
            f"{phase} {x}: validation return {figures['mean_return']:.2f}, "
            f"success {figures['success_rate']:.3f}"
        )
        self._plot()

    # --- checkpoints ------------------------------------------------------------------------
    def manifest(self, kind: str, hyper: dict[str, Any], progress: dict[str, Any]) -> dict:
        from hap_gym.learning.checkpoint import env_shape

        net = self.net.config() if kind == "pointer" else {"net_arch": hyper["ppo"]["mlp_net_arch"]}
        return {
            "env": self.env.unwrapped.env_spec.name,
            "policy": kind,
            "net": net,
            "env_shape": env_shape(self.env),
            "algo": self.config.algo,
            "hyperparameters": hyper,
            "training": progress,
            "tasks": self.config.tasks,
            "seed_paths": self.config.seed_paths,
            "subspace_feature": bool(self.config.subspace),
            "straight_free_feature": int(self.config.straight_free),
            "online": self.online.model_dump(),
            "command": self.command,
            "settings": self.config.model_dump(mode="json"),
            "code_version": self.code_version,
            "float_path": self.float_path,
            "evaluation": {"validation": self.evaluation, "reference": self.reference["agents"]},
        }

    def save_checkpoint(self, tag: str, module, opt, manifest: dict) -> None:
        from safetensors.torch import save_file

        from hap_gym.learning.checkpoint import optimizer_tensors, save_policy

        d = self.out / CHECKPOINTS / tag
        save_policy(d, module.state_dict(), manifest)
        ot, meta = optimizer_tensors(opt)
        save_file(ot or {"_empty": __import__("torch").zeros(0)}, str(d / "optimizer.safetensors"))
        (d / "optimizer.json").write_text(json.dumps(meta))

    def latest_checkpoint(self, phase: str) -> tuple[Path, dict] | None:
        from hap_gym.learning.checkpoint import read_manifest

        root = self.out / CHECKPOINTS
        best = None
        for d in sorted(root.glob(f"{phase}-*")) if root.is_dir() else []:
            try:
                man = read_manifest(d)
            except ValueError:
                continue
            if (d / "optimizer.json").is_file():
                best = (d, man)
        return best

    def load_checkpoint(self, d: Path, module, opt) -> None:
        from safetensors.torch import load_file

        from hap_gym.learning.checkpoint import check_compatible, load_policy, restore_optimizer

        state, man = load_policy(d)
        check_compatible(man, self.env, f"checkpoint {d}")
        module.load_state_dict(state, strict=True)
        restore_optimizer(
            opt,
            load_file(str(d / "optimizer.safetensors")),
            json.loads((d / "optimizer.json").read_text()),
        )
        self.log(f"resumed from {d}")

    def finish(self, module, kind: str, hyper: dict, progress: dict) -> None:
        from hap_gym.learning.checkpoint import save_policy

        self.evaluation = self.evaluate(module, kind)
        save_policy(self.out, module.state_dict(), self.manifest(kind, hyper, progress))

    # --- BC and DAgger ----------------------------------------------------------------------
    def _expert(self):
        from hap_gym.agents import make as make_agent

        return make_agent(self.config.expert, self.env)

    def _collect(self, seeds, steps, learner=None, beta=1.0, rng=None):
        from hap_gym.training.dataset import collect

        bar = _bar(steps, f"expert data (β={beta:.2f})", not self.progress)
        d = collect(
            self.env,
            self._expert(),
            seeds,
            self.online,
            learner=learner,
            beta=beta,
            rng=rng,
            max_steps=steps,
            progress=bar.update if bar else None,
        )
        if bar:
            bar.close()
        return d

    def _bc(self, steps: int) -> None:
        import torch

        from hap_gym.training.common import train_seed
        from hap_gym.training.dataset import Dataset
        from hap_gym.training.imitation import bc_train

        a = self.config
        path = self.out / "dataset.npz"
        if a.dataset is not None:
            from hap_gym.training.minari_io import PREFIX, load_minari

            data = load_minari(a.dataset[len(PREFIX) :], self.env, self.online)
            self.log(f"dataset {a.dataset}: {len(data)} rows from {data.meta['episodes']} episodes")
        elif path.is_file():
            data = Dataset.load_npz(path)
            had = data.meta.get("expert", "hap")  # datasets before the setting: HAP's
            if had != a.expert:
                raise ValueError(
                    f"{path}: a dataset of expert {had!r}, and this run's expert is "
                    f"{a.expert!r}: train into another --out or remove it"
                )
            self.log(f"dataset {path}: {len(data)} rows (reused)")
        else:
            seeds = [train_seed(a.seed, i) for i in range(10 * steps)]
            data = self._collect(seeds, steps)
            data.save_npz(path)
            self.log(f"dataset: {len(data)} rows from {data.meta['episodes']} expert episodes")
        st = a.bc
        opt = torch.optim.Adam(self.net.parameters(), lr=st.lr)
        start = 0
        ck = self.latest_checkpoint("bc")
        if ck is not None:
            self.load_checkpoint(ck[0], self.net, opt)
            start = int(ck[1]["training"]["epochs_done"])
        every = a.checkpoint_every or max(1, st.epochs // 5)
        hyper = {"bc": st.model_dump(), "hidden": a.hidden, "dataset_rows": len(data)}
        for epoch in range(start, st.epochs):
            _, losses = bc_train(
                self.net,
                data,
                st.model_copy(update={"epochs": epoch + 1}),
                seed=a.seed * 1000 + epoch,
                optimizer=opt,
                start_epoch=epoch,
            )
            if self.tb is not None:
                self.tb.add_scalar("bc/loss", losses[-1], epoch + 1)
            done = epoch + 1
            if done % every == 0 or done == st.epochs:
                figures = self.evaluate(self.net, "pointer")
                self.curve_point("bc", done, figures, losses[-1])
                self.save_checkpoint(
                    f"bc-{done:05d}",
                    self.net,
                    opt,
                    self.manifest("pointer", hyper, {"epochs_done": done}),
                )
        self.finish(self.net, "pointer", hyper, {"epochs_done": st.epochs})

    def _dagger(self) -> None:
        import torch

        from hap_gym.learning.inference import LoadedPolicy
        from hap_gym.training.common import train_seed
        from hap_gym.training.dataset import Dataset
        from hap_gym.training.imitation import bc_train, dagger_beta

        a = self.config
        st, dg = a.bc, a.dagger
        per_iter = max(1, a.timesteps // dg.iterations)
        opt = torch.optim.Adam(self.net.parameters(), lr=st.lr)
        path = self.out / "dataset.npz"
        start, data = 0, None
        ck = self.latest_checkpoint("dagger")
        if ck is not None and path.is_file():
            self.load_checkpoint(ck[0], self.net, opt)
            start = int(ck[1]["training"]["iterations_done"])
            data = Dataset.load_npz(path)
        hyper = {
            "bc": st.model_dump(),
            "hidden": a.hidden,
            "dagger_iters": dg.iterations,
            "dagger_decay": dg.decay,
            "steps_per_iter": per_iter,
        }
        policy = LoadedPolicy(self.net, {"policy": "pointer"}, self.env, "learner")
        for it in range(start, dg.iterations):
            beta = dagger_beta(it, 1.0, dg.decay)
            rng = np.random.default_rng([a.seed, it])
            seeds = [train_seed(a.seed, 10_000 * it + i) for i in range(10 * per_iter)]
            new = self._collect(
                seeds, per_iter, learner=policy.index if it else None, beta=beta, rng=rng
            )
            data = new if data is None else data.concat(new)
            data.save_npz(path)
            _, losses = bc_train(self.net, data, st, seed=a.seed * 1000 + it, optimizer=opt)
            figures = self.evaluate(self.net, "pointer")
            self.curve_point("dagger", it + 1, figures, losses[-1])
            self.save_checkpoint(
                f"dagger-{it + 1:03d}",
                self.net,
                opt,
                self.manifest("pointer", hyper, {"iterations_done": it + 1}),
            )
        self.finish(
            self.net,
            "pointer",
            {**hyper, "dataset_rows": len(data)},
            {"iterations_done": dg.iterations},
        )

    # --- PPO --------------------------------------------------------------------------------
    def _ppo(self, timesteps: int, init: str | None) -> None:
        from hap_gym.training.ppo import EveryN, make_model, make_vec_env, policy_module

        a = self.config
        st = a.ppo_settings(from_weights=init is not None)
        start = self._init_policy() if init == "policy" else None
        vec = make_vec_env(self.worker_envs(), a.envs, seed=a.seed * 100_000 + 60_000 + 10_000)
        tb = self.out / "tb" if self.tb is not None else None
        net_cfg = self.net.config() if self.net is not None else None
        model = make_model(vec, a.policy, st, a.seed, net_cfg, tb)
        module = policy_module(model, a.policy)
        done = 0
        ck = self.latest_checkpoint("ppo")
        if ck is not None:
            self.load_checkpoint(ck[0], module, model.policy.optimizer)
            done = int(ck[1]["training"]["timesteps_done"])
        elif init == "bc":
            module.load_state_dict(self.net.state_dict())
            self.log("PPO starts from the BC weights")
        elif start is not None:
            module.load_state_dict(start[0].state_dict())
            self.log(f"PPO starts from the weights of {a.init}")
        hyper = {"ppo": st.model_dump(mode="json"), "hidden": a.hidden, "envs": a.envs}
        every = a.checkpoint_every or max(st.n_steps * a.envs, timesteps // 5)

        def point(n: int) -> None:
            figures = self.evaluate(module, a.policy)
            self.curve_point("ppo", n, figures)
            self.save_checkpoint(
                f"ppo-{n:09d}",
                module,
                model.policy.optimizer,
                self.manifest(a.policy, hyper, {"timesteps_done": n}),
            )

        if done == 0:
            point(0)
        bar = _bar(timesteps, "PPO env steps", not self.progress, initial=done)
        model.num_timesteps = done
        t0 = time.perf_counter()
        if timesteps > done:
            model.learn(
                timesteps - done,
                callback=EveryN(every, point, bar),
                reset_num_timesteps=False,
            )
        dt = time.perf_counter() - t0
        if bar:
            bar.close()
        n = model.num_timesteps
        if n - done > 0:
            self.log(f"PPO: {n - done} env steps in {dt:.0f} s ({(n - done) / dt:.0f} steps/s)")
        vec.close()
        if self.net is not None:
            self.net.load_state_dict(module.state_dict())
        origin: dict[str, Any] = {"from": init or "scratch"}
        if start is not None:
            origin["init"] = {"path": a.init, "sha256": start[1]}
        self.finish(module, a.policy, hyper, {"timesteps_done": n, **origin})

    def worker_envs(self):
        """PPO's worker env factory: the run's env, tasks (or its mix of counts) and motion
        mode, the subspace feature if on, the jerk term if set."""
        from hap_gym.training.common import EnvFactory

        a = self.config
        subspace = self.online if a.subspace else None
        return EnvFactory(
            a.env, a.tasks, None, a.motion, subspace, a.jerk_penalty, a.straight_free,
            dict(a.motion_settings) or None, a.task_mix,
        )  # fmt: skip

    def _init_policy(self) -> tuple[Any, str]:
        """The `init` policy's network (refused, naming `init`, unless it is a pointer policy
        of this env with this run's features and width) and its weights' sha256. A policy
        without the straight-line feature starts a run with it (`straight_free` > 0): its
        first layer gets a zero column for the new feature (`pad_straight_free`), so the run
        starts from the same policy."""
        from hap_gym.agents.policy import resolve_policy_path
        from hap_gym.learning.inference import LoadedPolicy

        a = self.config
        try:
            start = LoadedPolicy.from_dir(resolve_policy_path(a.init), self.env)
        except (OSError, ValueError) as e:
            raise TrainConfigError(f"init: {e}") from None
        module = start.module
        if start.kind == "pointer" and self.spec.straight_free and not module.spec.straight_free:
            from hap_gym.learning.networks import pad_straight_free

            module = pad_straight_free(module, self.spec.straight_free)
            self.log(f"init: {a.init} gains the straight-line feature (a zero weight column)")
        if start.kind != "pointer" or module.config() != self.net.config():
            raise TrainConfigError(
                f"init: {a.init} is a {start.kind} policy of network {start.module.config()}, "
                f"not this run's pointer network {self.net.config()} (set hidden and subspace "
                "as it was trained)"
            )
        return module, str(start.manifest.get("sha256", ""))

    # --- learning curve plot ----------------------------------------------------------------
    def _plot(self) -> None:
        if not self.curve_path.is_file():
            return
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        rows = list(csv.DictReader(self.curve_path.open()))
        phases = list(dict.fromkeys(r["phase"] for r in rows))
        fig, axes = plt.subplots(1, len(phases), figsize=(5 * len(phases), 3.6), squeeze=False)
        xlabel = {"bc": "BC epoch", "dagger": "DAgger iteration", "ppo": "PPO env steps"}
        colors = {"hap": "tab:green", "greedy": "tab:orange", "random": "tab:gray"}
        for ax, ph in zip(axes[0], phases, strict=True):
            pts = [r for r in rows if r["phase"] == ph]
            ax.plot(
                [float(r["x"]) for r in pts],
                [float(r["mean_return"]) for r in pts],
                "o-",
                color="tab:blue",
                label="policy",
            )
            for name, m in self.reference["agents"].items():
                ax.axhline(m["mean_return"], ls="--", color=colors.get(name), label=name)
            ax.set_xlabel(xlabel.get(ph, ph))
            ax.set_ylabel("validation mean return")
            ax.legend(fontsize=8)
        fig.suptitle(
            f"{self.config.env}, {self.config.tasks} tasks, {self.config.algo} "
            f"({self.config.policy})"
        )
        fig.tight_layout()
        fig.savefig(self.out / "curve.png", dpi=90)
        plt.close(fig)


def _bar(total: int, desc: str, off: bool, initial: int = 0):
    if off:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit="step", file=sys.stderr)


def _tb_writer(path: Path):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(path))
