"""Environment specs: the YAML files in `envs/`, validated into typed objects.

A bad spec fails with `SpecError`, whose message names the file, the field path and what is wrong.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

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
    seeds: int = Field(64, gt=0, description="numeric: restarts per pose (a fixed, seeded set)")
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
    motion: dict[str, Any] = Field(default_factory=dict)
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
    return sorted(p.stem for p in envs_dir().glob("*.yaml"))


def _env_file(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") and p.exists():
        return p
    candidate = envs_dir() / f"{name_or_path}.yaml"
    if candidate.exists():
        return candidate
    raise SpecError(f"unknown environment {str(name_or_path)!r}: known are {available_envs()}")


def _format_errors(path: Path, err: ValidationError) -> str:
    lines = [f"{path}: invalid environment spec"]
    for e in err.errors():
        loc = ".".join(str(x) for x in e["loc"]) or "<root>"
        lines.append(f"  {loc}: {e['msg']}")
    return "\n".join(lines)


def load_env_spec(name_or_path: str | Path) -> EnvSpec:
    """Load and validate `envs/<name>.yaml` (or a YAML path)."""
    path = _env_file(name_or_path)
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise SpecError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(raw, dict):
        raise SpecError(f"{path}: top level must be a mapping of fields")
    try:
        spec = EnvSpec.model_validate({**raw, "source": str(path)})
    except ValidationError as e:
        raise SpecError(_format_errors(path, e)) from None
    urdf = spec.robot.urdf_path()
    if not urdf.is_file():
        raise SpecError(f"{path}: robot.urdf: file not found: {urdf}")
    return spec
