"""Environment specs: the YAML files in `envs/`, validated into typed objects.

A bad spec fails with `SpecError`, whose message names the file, the field path and what is wrong.
"""

from __future__ import annotations

import difflib
import hashlib
import json
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from hap_gym.config.hap import HAPSpec
from hap_gym.config.motion import MotionSpec
from hap_gym.util.paths import data_root, envs_dir

Vec3 = tuple[float, float, float]


class SpecError(ValueError):
    """A spec file is malformed; the message names file, field and problem."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class IKSpec(_Strict):
    """How all IK solutions of a pose are found."""

    solver: Literal["ur_analytic", "numeric"]
    ur_model: str = "ur5"
    restarts: int = Field(64, gt=0, description="numeric: restarts per pose (a fixed, seeded set)")
    iterations: int = Field(60, gt=0)
    tolerance_pos: float = Field(1e-6, gt=0)
    tolerance_rot: float = Field(1e-5, gt=0)
    dedupe_tol: float = Field(0.05, gt=0, description="numeric: L-inf rad under which two are one")
    seed: int = 0


class RobotSpec(_Strict):
    urdf: str
    tool_frame: str = "tool_tip"
    acceleration_limits: list[float] = Field(min_length=1)
    ik: IKSpec

    @field_validator("acceleration_limits")
    @classmethod
    def _positive(cls, v: list[float]) -> list[float]:
        if any(a <= 0 for a in v):
            raise ValueError("every acceleration limit must be > 0")
        return v

    def urdf_path(self) -> Path:
        return resolve_data_path(self.urdf)


class BaseSpec(_Strict):
    """Base poses of the arm in the world: one for a static arm, several for a mobile base."""

    poses: list[tuple[float, float, float, float]] = Field(min_length=1, description="x y z yaw")
    pedestal_radius: float = Field(0.0, ge=0)
    pedestal_height: float = Field(0.0, ge=0)
    home_index: int = Field(0, ge=0, description="base pose at which the home pose is solved")

    @model_validator(mode="after")
    def _home_index(self) -> BaseSpec:
        if self.home_index >= len(self.poses):
            raise ValueError(f"home_index {self.home_index} but only {len(self.poses)} base poses")
        return self


class PoseSpec(_Strict):
    position: Vec3
    rpy: Vec3 = (0.0, 0.0, 0.0)


class ShelfSpec(_Strict):
    """A bookshelf of boxes: `columns` x `rows` cells, open towards -x."""

    front_x: float = Field(description="x of the shelf's open front face")
    center_y: float = 0.0
    bottom_z: float
    width: float = Field(gt=0)
    depth: float = Field(gt=0)
    height: float = Field(gt=0)
    thickness: float = Field(0.02, gt=0)
    rows: int = Field(gt=0)
    columns: int = Field(1, gt=0)
    floor: bool = True


class GridSpec(_Strict):
    """The offline task space: poses in each cell pointing into the shelf, plus a front plane."""

    spacing: float = Field(gt=0, description="grid step inside the cells (m)")
    depths: list[float] = Field(min_length=1, description="tip depth behind the shelf front (m)")
    margin: float = Field(0.06, ge=0, description="clearance from boards and sides (m)")
    front_plane_offset: float | None = Field(
        0.12, description="plane x = front_x - offset; None: no plane"
    )
    front_plane_spacing: float | None = None


class TaskSampling(_Strict):
    """Online tasks: positions uniform in the cells' volume, pointing into the shelf."""

    max_tasks: int = Field(30, gt=0)
    max_candidates: int = Field(256, gt=0, description="candidate slots per task in the gym env")
    default_tasks: int = Field(10, gt=0)
    depth_range: tuple[float, float] = (0.05, 0.20)
    tilt_max: float = Field(0.0, ge=0, description="random tilt of the approach axis (rad)")

    @model_validator(mode="after")
    def _order(self) -> TaskSampling:
        if self.default_tasks > self.max_tasks:
            raise ValueError("default_tasks must be <= max_tasks")
        if self.depth_range[0] > self.depth_range[1]:
            raise ValueError("depth_range must be (low, high) with low <= high")
        return self


class ObjectSampling(_Strict):
    """Unknown objects (boxes and cylinders) standing on the boards near the back."""

    count: tuple[int, int] = (2, 5)
    size_range: tuple[float, float] = (0.04, 0.10)
    height_range: tuple[float, float] = (0.05, 0.15)
    back_band: float = Field(0.08, ge=0, description="objects stand within this of the back (m)")

    @model_validator(mode="after")
    def _order(self) -> ObjectSampling:
        for name in ("count", "size_range", "height_range"):
            lo, hi = getattr(self, name)
            if lo < 0 or lo > hi:
                raise ValueError(f"{name} must be (low, high) with 0 <= low <= high")
        return self


class EnvSpec(_Strict):
    name: str
    gym_id: str
    robot: RobotSpec
    base: BaseSpec
    home: PoseSpec
    shelf: ShelfSpec
    grid: GridSpec
    tasks: TaskSampling = TaskSampling()
    objects: ObjectSampling = ObjectSampling()
    motion: MotionSpec = MotionSpec()
    hap: HAPSpec = Field(description="HAP's decomposition parameters (hap_gym.config.hap)")
    source: str = Field("", exclude=True)

    @property
    def mobile(self) -> bool:
        return len(self.base.poses) > 1

    def digest(self, exclude: tuple[str, ...] = ()) -> str:
        """Hash of the spec's content (without the top-level fields `exclude`) and its robot
        file: keys caches."""
        content = self.model_dump(mode="json", exclude=set(exclude))
        h = hashlib.sha256(json.dumps(content, sort_keys=True).encode())
        h.update(self.robot.urdf_path().read_bytes())
        return h.hexdigest()[:16]


def resolve_data_path(rel: str) -> Path:
    """A path in a spec is relative to the data root (the checkout, or the wheel's `_data`)."""
    p = Path(rel)
    return p if p.is_absolute() else data_root() / p


def available_envs() -> list[str]:
    """Names of the env files in `envs/` (a file there is an env; see `load_env_spec`)."""
    return sorted(p.stem for p in envs_dir().glob("*.yaml"))


def _env_file(name_or_path: str | Path) -> Path:
    """The YAML file of an env: a name in `envs/`, or a path to a `.yaml`/`.yml` file. Anything
    that looks like a path (a folder separator or a YAML suffix) is taken as one."""
    text = str(name_or_path)
    p = Path(name_or_path).expanduser()
    looks_like_path = isinstance(name_or_path, Path) or "/" in text or "\\" in text
    if p.suffix in (".yaml", ".yml") or looks_like_path:
        if p.is_file():
            if p.suffix not in (".yaml", ".yml"):
                raise SpecError(f"{p}: an env file must end in .yaml or .yml")
            return p
        what = "is a folder, not an env file" if p.is_dir() else "no such env file"
        raise SpecError(f"{p}: {what} (or give an env name: {', '.join(available_envs())})")
    candidate = envs_dir() / f"{text}.yaml"
    if candidate.is_file():
        return candidate
    raise SpecError(
        f"unknown environment {text!r}: known are {', '.join(available_envs())}, "
        "or give the path of an env YAML file"
    )


def read_env_file(path: Path) -> tuple[dict[str, Any], yaml.Node]:
    """The top-level mapping of an env file and its YAML node tree (for line numbers).
    A syntax error is a `SpecError` naming the file, line and column."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise SpecError(f"{path}: cannot read the env file: {e}") from None
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        raw = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
        where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark is not None else str(path)
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        context, cmark = getattr(e, "context", None), getattr(e, "context_mark", None)
        detail = problem
        if context:
            detail += f" ({context}" + (f" at line {cmark.line + 1})" if cmark else ")")
        raise SpecError(f"{where}: not valid YAML: {detail}") from None
    if not isinstance(raw, dict):
        raise SpecError(f"{path}:1: the top level must be a mapping of fields")
    return raw, node


def _line_of(node: yaml.Node | None, loc: tuple) -> int:
    """1-based line of the deepest node along `loc` (a key's line for a mapping entry)."""
    line = 1
    for part in loc:
        if isinstance(node, yaml.MappingNode):
            hit = next(((k, v) for k, v in node.value if k.value == str(part)), None)
            if hit is None:
                break
            line, node = hit[0].start_mark.line + 1, hit[1]
        elif isinstance(node, yaml.SequenceNode) and isinstance(part, int):
            if not 0 <= part < len(node.value):
                break
            node = node.value[part]
            line = node.start_mark.line + 1
        else:
            break
    return line


def _model_at(loc: tuple) -> type[BaseModel] | None:
    """The spec model that owns the field at `loc` (for the known names of a typo)."""
    model: Any = EnvSpec
    for part in loc:
        field = model.model_fields.get(str(part)) if isinstance(model, type) else None
        if field is None:
            return None
        model = field.annotation
    return model if isinstance(model, type) and issubclass(model, BaseModel) else None


def _format_errors(path: Path, err: ValidationError, node: yaml.Node | None = None) -> str:
    """One line per problem: `file:line: field.path: what is wrong` (unknown fields name the
    closest known one)."""
    lines = []
    for e in err.errors():
        loc = tuple(x for x in e["loc"] if x != "source")
        name = ".".join(str(x) for x in loc) or "<root>"
        msg = e["msg"]
        if e["type"] == "extra_forbidden" and loc:
            owner = _model_at(loc[:-1])
            known = [n for n in owner.model_fields if n != "source"] if owner else []
            close = difflib.get_close_matches(str(loc[-1]), known, n=1)
            msg = "unknown field" + (f" (did you mean {close[0]!r}?)" if close else "")
            if known and not close:
                msg += f" (known: {', '.join(known)})"
        lines.append(f"{path}:{_line_of(node, loc)}: {name}: {msg}")
    return "\n".join(lines)


def load_env_spec(name_or_path: str | Path) -> EnvSpec:
    """Load and validate `envs/<name>.yaml`, or an env file anywhere (a `.yaml`/`.yml` path).
    Every problem is a `SpecError` naming the file, the line and the field."""
    path = _env_file(name_or_path)
    raw, node = read_env_file(path)
    try:
        spec = EnvSpec.model_validate({**raw, "source": str(path)})
    except ValidationError as e:
        raise SpecError(_format_errors(path, e, node)) from None
    urdf = spec.robot.urdf_path()
    if not urdf.is_file():
        line = _line_of(node, ("robot", "urdf"))
        raise SpecError(f"{path}:{line}: robot.urdf: file not found: {urdf}")
    return spec
