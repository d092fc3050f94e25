"""Agent files (`agents/<name>.yaml`), validated into typed objects.

One pydantic model per `kind`, a discriminated union on that field. A bad file fails with
`AgentConfigError`, whose message names the file, the field path and what is wrong. The models
hold settings only; `hap_gym.agents` turns them into agents.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal, get_args

import yaml
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from hap_gym.util.paths import agents_dir

Seeds = Literal["roadmap", "straight"]
#: a learned agent's motion seeds (`hap.subspaces.Subspaces.seed_path`): the roadmap rule,
#: the same with straight lines inside one subspace, or straight lines only
PolicySeeds = Literal["roadmap", "hybrid", "straight"]
SEED_KINDS: tuple[str, ...] = get_args(PolicySeeds)


class AgentConfigError(ValueError):
    """An agent file is malformed or unknown; the message names file, field and problem."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class HAPOnlineSpec(_Strict):
    """HAP's online stage (Alg. 5): the settings of the decomposition's online services
    (`hap.subspaces.Subspaces`: matching, labelling, locating) and of HAP's TSPs."""

    k_nearest: int = Field(10, gt=0, description="mapped nodes of a subspace tried per task")
    match_threshold: float = Field(
        0.7, gt=0, description="C-space L2 (rad) under which a candidate matches a mapped node"
    )
    tsp_time_limit_s: float = Field(
        0.03, gt=0, description="OR-Tools guided local search budget for large groups (s)"
    )
    drop_smallest_subspaces: int = Field(0, ge=0, description="subspaces left out, smallest first")


class _Agent(_Strict):
    source: str = Field("", exclude=True, description="the file it was read from")


class HAPAgentConfig(_Agent):
    """HAP: the env's decomposition (offline stage) and the online matching + TSPs."""

    kind: Literal["hap"]
    seed_paths: Seeds = Field(
        "roadmap", description="roadmap paths (HAP) or straight lines (HAP-no-prior) as seeds"
    )
    online: HAPOnlineSpec = HAPOnlineSpec()


class RoboTSPAgentConfig(_Agent):
    """RoboTSP (Suarez-Ruiz et al., ICRA 2018)."""

    kind: Literal["robotsp"]
    seed_paths: Literal["straight"] = "straight"


class ClusterRTSPAgentConfig(_Agent):
    """Cluster-RTSP (Wong et al., TMech 2020)."""

    kind: Literal["cluster-rtsp"]
    seed_paths: Literal["straight"] = "straight"
    kmax_cluster: int | None = Field(None, gt=0, description="None: the number of tasks")
    seed: int = 0


class GreedyAgentConfig(_Agent):
    """Nearest (C-space L2) closest candidate next."""

    kind: Literal["greedy"]
    seed_paths: Literal["straight"] = "straight"


class RandomAgentConfig(_Agent):
    """Uniformly random order and candidates: the floor of a comparison."""

    kind: Literal["random"]
    seed_paths: Literal["straight"] = "straight"
    seed: int = 0


class PolicyAgentConfig(_Agent):
    """A learned policy: `path` is its directory (weights + manifest), relative to the data root
    (the checkout) unless absolute, like the paths in env specs."""

    kind: Literal["policy"]
    path: str = Field(min_length=1)
    seed_paths: PolicySeeds | None = Field(
        None, description="motion seeds: roadmap, hybrid or straight (default: the manifest's)"
    )


AgentConfig = Annotated[
    HAPAgentConfig
    | RoboTSPAgentConfig
    | ClusterRTSPAgentConfig
    | GreedyAgentConfig
    | RandomAgentConfig
    | PolicyAgentConfig,
    Field(discriminator="kind"),
]
KINDS = ("hap", "robotsp", "cluster-rtsp", "greedy", "random", "policy")
_ADAPTER: TypeAdapter[AgentConfig] = TypeAdapter(AgentConfig)


def available_agents() -> list[str]:
    """Names of the agent files in `agents/`."""
    return sorted(p.stem for p in agents_dir().glob("*.yaml"))


def agent_file(name: str) -> Path:
    """`agents/<name>.yaml`, or `name` itself if it is a YAML path."""
    path = Path(name) if name.endswith((".yaml", ".yml")) else agents_dir() / f"{name}.yaml"
    if not path.is_file():
        raise AgentConfigError(f"unknown agent {name!r}: known are {available_agents()}")
    return path


def _format_errors(path: Path, err: ValidationError) -> str:
    lines = [f"{path}: invalid agent file"]
    for e in err.errors():
        loc = [str(x) for x in e["loc"]]
        if len(loc) > 1 and loc[0] in KINDS:
            loc = loc[1:]  # the union's branch name: the file's `kind` says it already
        lines.append(f"  {'.'.join(loc) or '<root>'}: {e['msg']}")
    return "\n".join(lines)


def parse_agent_config(raw: object, source: str | Path) -> AgentConfig:
    """Validate a mapping read from `source` (named in the errors)."""
    path = Path(source)
    if not isinstance(raw, dict):
        raise AgentConfigError(f"{path}: top level must be a mapping of fields")
    try:
        return _ADAPTER.validate_python({**raw, "source": str(path)})
    except ValidationError as e:
        raise AgentConfigError(_format_errors(path, e)) from None


def load_agent_config(name: str) -> AgentConfig:
    """Load and validate `agents/<name>.yaml` (or a YAML path)."""
    path = agent_file(name)
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise AgentConfigError(f"{path}: not valid YAML: {e}") from None
    return parse_agent_config(raw if raw is not None else {}, path)
