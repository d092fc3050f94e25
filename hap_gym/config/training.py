"""Training settings (`hap-gym train ENV --config FILE`), validated into one typed object.

`TrainConfig` holds every setting of a training run and is the only place with their defaults:
BC (`BCSpec`), DAgger (`DaggerSpec`), PPO from scratch (`PPOSpec`) and PPO from cloned weights
(`FineTuneSpec`, bc+ppo's second phase and `bench train --init`). A settings file is YAML in the
style of rl-zoo's hyperparameter files: any subset of the fields, the rest at their defaults
(`hyperparams/<name>.yaml` are the shipped policies' settings). `load_train_config(file,
overrides)` applies the CLI's flags over the file's fields; a bad field fails with
`TrainConfigError`, naming the file, the line and the field (or the flag that set it).
"""

from __future__ import annotations

import difflib
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from hap_gym.config.agents import PolicySeeds
from hap_gym.util.paths import hyperparams_dir

Algo = Literal["bc", "dagger", "ppo", "bc+ppo"]
ALGOS: tuple[str, ...] = ("bc", "dagger", "ppo", "bc+ppo")


class TrainConfigError(ValueError):
    """A training settings file or flag is malformed; the message names file, field and
    problem."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class BCSpec(_Strict):
    """Behaviour cloning (and each DAgger iteration's fit)."""

    epochs: int = Field(20, ge=1, description="BC epochs (DAgger: per iteration)")
    batch_size: int = Field(32, ge=1)
    lr: float = Field(1e-3, gt=0, description="Adam learning rate")
    weight_decay: float = Field(0.0, ge=0)
    value_coef: float = Field(0.05, ge=0, description="weight of the value head's regression")
    gamma: float = Field(0.99, gt=0, le=1, description="discount of the value targets")


class DaggerSpec(_Strict):
    """DAgger's schedule: the expert acts with probability β_i = decay^i at iteration i."""

    iterations: int = Field(4, ge=1)
    decay: float = Field(0.5, gt=0, le=1)


class PPOSpec(_Strict):
    """MaskablePPO's settings (sb3-contrib names), from fresh weights."""

    n_steps: int = Field(128, ge=1, description="env steps per env per rollout")
    batch_size: int = Field(64, ge=1)
    n_epochs: int = Field(4, ge=1)
    learning_rate: float = Field(3e-4, gt=0)
    gamma: float = Field(0.99, gt=0, le=1)
    gae_lambda: float = Field(0.95, gt=0, le=1)
    clip_range: float = Field(0.2, gt=0)
    ent_coef: float = Field(0.01, ge=0)
    vf_coef: float = Field(0.5, ge=0)
    max_grad_norm: float = Field(0.5, gt=0)
    mlp_net_arch: tuple[int, ...] = Field((64, 64), min_length=1, description="--policy mlp")


class FineTuneSpec(PPOSpec):
    """PPO from cloned weights: gentler steps, so the cloned policy is not undone."""

    learning_rate: float = Field(1e-4, gt=0)
    clip_range: float = Field(0.1, gt=0)
    ent_coef: float = Field(0.0, ge=0)


class TrainConfig(_Strict):
    """Every setting of one `hap-gym train` run (the output folder and progress bars aside).

    `timesteps` counts env steps: PPO's training steps; BC's expert dataset size; DAgger's total
    over its iterations; for bc+ppo the PPO phase (`bc_timesteps` sizes its BC dataset).
    `tasks` None: the env's `tasks.default_tasks` (`resolved()` fills it in)."""

    env: str = Field(description="env name in envs/ or env YAML path")
    algo: Algo = "bc"
    policy: Literal["pointer", "mlp"] = "pointer"
    timesteps: int = Field(3000, ge=1, description="env steps (see above)")
    bc_timesteps: int = Field(2000, ge=1, description="bc+ppo: BC dataset steps")
    tasks: int | None = Field(None, ge=1, description="tasks per episode; None: the env's")
    task_mix: tuple[int, ...] | None = Field(
        None,
        min_length=1,
        description="PPO: each training episode's task count is drawn uniformly from these "
        "counts (the pointer network takes any count); validation and the references stay at "
        "`tasks`. None: every episode has `tasks` tasks",
    )
    envs: int = Field(2, ge=1, description="subprocess envs (PPO)")
    seed: int = Field(0, ge=0)
    subspace: bool = Field(False, description="add the HAP-subspace slot feature")
    straight_free: int = Field(
        0,
        ge=0,
        description="add the straight-line slot feature: whether the straight line to each of "
        "this many valid candidates nearest the robot is free (0: off; PPO of a pointer policy)",
    )
    hidden: int = Field(32, ge=1, description="pointer width")
    eval_episodes: int = Field(4, ge=1, description="validation episodes per curve point")
    checkpoint_every: int = Field(0, ge=0, description="PPO env steps / BC epochs; 0 = auto")
    seed_paths: PolicySeeds = Field(
        "roadmap", description="the policy's motion seeds as an agent (roadmap, hybrid, straight)"
    )
    jerk_penalty: float = Field(
        0.0,
        ge=0,
        description="PPO: the training reward is the env's minus this many seconds per 1,000 "
        "of each move's paper-measure max jerk (0: the env's reward; validation always uses it)",
    )
    motion: Literal["fast", "full"] = Field(
        "fast",
        description="the motion mode PPO trains and validates in (fast: the cheap proxy; full: "
        "the optimiser and BIT*, the mode that scores, for fine-tuning from `init`)",
    )
    motion_settings: dict[str, Any] = Field(
        default_factory=dict,
        description="fields of the env file's motion: section replaced in every env of the run "
        "(training, validation, references), e.g. {fallback_max_checks: N}: full mode's BIT* on "
        "a work budget, so the run repeats bit for bit on any machine",
    )
    init: str | None = Field(
        None,
        description="ppo: start from this pointer policy's weights (a policy directory, e.g. "
        "assets/policies/ppo-ur5) with the `fine_tune` settings, instead of fresh weights",
    )
    expert: str = Field(
        "hap",
        description="bc, dagger, bc+ppo: the planner agent (agents/<name>.yaml or a YAML path) "
        "whose actions are imitated",
    )
    dataset: str | None = Field(
        None,
        description="bc: learn from this dataset (minari:ID, a Minari dataset of the expert's "
        "episodes) instead of collecting one",
    )
    bc: BCSpec = BCSpec()
    dagger: DaggerSpec = DaggerSpec()
    ppo: PPOSpec = PPOSpec()
    fine_tune: FineTuneSpec = FineTuneSpec()

    @model_validator(mode="after")
    def _consistent(self) -> TrainConfig:
        if self.policy == "mlp" and self.algo != "ppo":
            raise ValueError("policy mlp is the flat PPO baseline: use it with algo ppo")
        if self.jerk_penalty > 0 and self.algo not in ("ppo", "bc+ppo"):
            raise ValueError("jerk_penalty shapes PPO's reward: use it with algo ppo or bc+ppo")
        if self.policy == "mlp" and self.subspace:
            raise ValueError("subspace is a pointer-policy feature (policy pointer)")
        if self.task_mix is not None:
            if self.algo not in ("ppo", "bc+ppo") or self.policy != "pointer":
                raise ValueError(
                    "task_mix draws PPO's episode task counts for a pointer policy (whose "
                    f"weights take any count): use it with algo ppo or bc+ppo and policy "
                    f"pointer, not algo {self.algo} with policy {self.policy}"
                )
            if min(self.task_mix) < 1:
                raise ValueError(f"task_mix: every count must be >= 1, got {list(self.task_mix)}")
        if self.straight_free and (self.algo != "ppo" or self.policy != "pointer"):
            raise ValueError(
                "straight_free is checked on each episode's scene, which a dataset does not "
                f"store: use it with algo ppo and policy pointer, not algo {self.algo} with "
                f"policy {self.policy}"
            )
        if self.expert != "hap":
            _check_expert(self.expert, self.algo)
        if self.init is not None and (self.algo != "ppo" or self.policy != "pointer"):
            raise ValueError(
                f"init: fine-tuning from {self.init!r} is PPO of a pointer policy (algo ppo, "
                f"policy pointer), not algo {self.algo} with policy {self.policy}"
            )
        if self.motion == "full" and self.algo not in ("ppo", "bc+ppo"):
            raise ValueError(
                "motion: full trains PPO in full mode; BC and DAgger collect the expert's "
                "actions, which fast mode ranks as full mode does: leave it fast"
            )
        if self.motion_settings:
            from hap_gym.config.motion import MotionSpec, with_motion_settings

            with_motion_settings(MotionSpec(), self.motion_settings)  # names a bad field
        if self.dataset is not None:
            if self.algo != "bc":
                raise ValueError("dataset: only bc learns from a given dataset")
            if not self.dataset.startswith("minari:"):
                raise ValueError(f"dataset: give minari:ID, got {self.dataset!r}")
        return self

    def resolved(self) -> TrainConfig:
        """The settings with `tasks` set (the env's `tasks.default_tasks` if None) and checked
        against the env's `tasks.max_tasks`."""
        from hap_gym.config.motion import with_motion_settings
        from hap_gym.config.spec import load_env_spec

        spec = load_env_spec(self.env)
        try:
            with_motion_settings(spec.motion, self.motion_settings)
        except ValueError as e:
            raise TrainConfigError(f"{e} (over the motion: section of {spec.source})") from None
        tasks = spec.tasks.default_tasks if self.tasks is None else self.tasks
        if tasks > spec.tasks.max_tasks:
            raise TrainConfigError(
                f"tasks: {tasks} is above the env's tasks.max_tasks {spec.tasks.max_tasks} "
                f"({spec.source})"
            )
        top = max(self.task_mix or (tasks,))
        if top > spec.tasks.max_tasks:
            raise TrainConfigError(
                f"task_mix: {top} is above the env's tasks.max_tasks {spec.tasks.max_tasks} "
                f"({spec.source})"
            )
        return self.model_copy(update={"tasks": tasks})

    def ppo_settings(self, from_weights: bool) -> PPOSpec:
        """PPO's settings: `fine_tune` when starting from given (cloned) weights, else `ppo`."""
        return self.fine_tune if from_weights else self.ppo


def _check_expert(name: str, algo: str) -> None:
    """An expert other than HAP must be a planner agent file, and only the imitation phases
    (bc, dagger, bc+ppo) use one."""
    from hap_gym.config.agents import PolicyAgentConfig, load_agent_config

    if algo == "ppo":
        raise ValueError(f"expert: {name!r} is imitated by bc, dagger or bc+ppo, not by ppo")
    try:
        cfg = load_agent_config(name)
    except ValueError as e:
        raise ValueError(f"expert: {e}") from None
    if isinstance(cfg, PolicyAgentConfig):
        raise ValueError(
            f"expert: {name!r} is a learned policy; the expert must be a planner (hap, robotsp, "
            "cluster-rtsp, greedy, ...)"
        )


def config_file(name: str | Path) -> Path:
    """A settings file: a YAML path as given, else the shipped `hyperparams/<name>.yaml` (also
    when given as `hyperparams/<name>.yaml` from another folder)."""
    p = Path(name)
    if p.is_file():
        return p
    shipped = hyperparams_dir() / f"{p.stem}.yaml"
    if p.parent in (Path("."), Path(hyperparams_dir().name)) and shipped.is_file():
        return shipped
    known = ", ".join(sorted(f.stem for f in hyperparams_dir().glob("*.yaml")))
    raise TrainConfigError(f"settings file {name}: not found (shipped: {known})")


def _read(path: Path) -> tuple[dict[str, Any], yaml.Node | None]:
    try:
        text = path.read_text(encoding="utf-8")
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        raw = yaml.safe_load(text)
    except OSError as e:
        raise TrainConfigError(f"{path}: cannot read the settings file: {e}") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else str(path)
        raise TrainConfigError(f"{where}: not valid YAML: {getattr(e, 'problem', e)}") from None
    if raw is None:
        return {}, node
    if not isinstance(raw, dict):
        raise TrainConfigError(f"{path}:1: the top level must be a mapping of fields")
    return raw, node


def _line(node: yaml.Node | None, loc: tuple) -> int | None:
    """1-based line of the key at `loc` in the file's node tree (None if not in the file)."""
    line = None
    for part in loc:
        if not isinstance(node, yaml.MappingNode):
            return line
        hit = next(((k, v) for k, v in node.value if k.value == str(part)), None)
        if hit is None:
            return line
        line, node = hit[0].start_mark.line + 1, hit[1]
    return line


def _known(loc: tuple) -> list[str]:
    model: Any = TrainConfig
    for part in loc:
        field = model.model_fields.get(str(part)) if isinstance(model, type) else None
        if field is None:
            return []
        model = field.annotation
    return list(model.model_fields) if isinstance(model, type) else []


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_train_config(
    path: str | Path | None = None,
    overrides: dict[str, Any] | None = None,
    flags: dict[tuple[str, ...], str] | None = None,
) -> TrainConfig:
    """The settings of a file (None: the defaults) with `overrides` (a nested mapping of
    fields, e.g. the CLI's flags) applied over it. `flags` names the flag that set a field
    (field path -> `--flag`), for the errors; other errors name the file and line."""
    raw, node, where = {}, None, "training settings"
    if path is not None:
        p = config_file(path)
        raw, node = _read(p)
        where = str(p)
    try:
        return TrainConfig.model_validate(_merge(raw, overrides or {}))
    except ValidationError as err:
        lines = []
        for e in err.errors():
            loc = tuple(e["loc"])
            name = ".".join(str(x) for x in loc) or "<root>"
            msg = e["msg"].removeprefix("Value error, ")
            if e["type"] == "extra_forbidden" and loc:
                known = _known(loc[:-1])
                close = difflib.get_close_matches(str(loc[-1]), known, n=1)
                msg = "unknown field" + (
                    f" (did you mean {close[0]!r}?)" if close else f" (known: {', '.join(known)})"
                )
            flag = next((f for fl, f in (flags or {}).items() if fl == loc[: len(fl)]), None)
            if not loc:  # a rule across fields
                lines.append(msg if path is None else f"{where}: {msg}")
            elif flag is not None:
                lines.append(f"{flag}: {msg} ({name})")
            else:
                line = _line(node, loc)
                lines.append(f"{where}{f':{line}' if line else ''}: {name}: {msg}")
        raise TrainConfigError("\n".join(lines)) from None
