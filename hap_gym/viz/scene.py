"""The scene of a trace: shelf, bases and legends (static), objects and pedestal (per episode),
and the task markers (status dot, subspace ring, short label off the marker, approach arrow)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr

from hap_gym.config.spec import EnvSpec
from hap_gym.scene.layout import shelf_boxes
from hap_gym.viz.style import (
    CURRENT,
    NO_SUBSPACE,
    OBJECT_COLOR,
    SHELF_COLOR,
    STATUS_CLASSES,
    SUBSPACE_PALETTE,
    status_context,
    subspace_class,
    subspace_context,
)

TASK_RADIUS = 0.018
CURRENT_RADIUS = 0.03
RING_RADIUS = 0.036
LABEL_OFFSET = np.array([0.0, 0.0, 0.05])  # labels sit above their marker, not on it


def _yaw(yaw: float) -> rr.RotationAxisAngle:
    return rr.RotationAxisAngle((0, 0, 1), radians=yaw)


def scene_eye(spec: EnvSpec) -> tuple[np.ndarray, np.ndarray]:
    """(eye position, look target) framing the shelf and the robot's bases: above and behind
    the robot, off to the side, so the view looks into the shelf's open face."""
    boxes = shelf_boxes(spec.shelf)
    lo = np.min([np.subtract(b.center, b.half) for b in boxes], axis=0)
    hi = np.max([np.add(b.center, b.half) for b in boxes], axis=0)
    bases = np.array([p[:3] for p in spec.base.poses], dtype=float)
    lo, hi = np.minimum(lo, bases.min(0)), np.maximum(hi, bases.max(0))
    shelf_c = (np.min([b.center for b in boxes], 0) + np.max([b.center for b in boxes], 0)) / 2
    target = 0.6 * shelf_c + 0.4 * (lo + hi) / 2  # the shelf a little closer to the centre
    d = bases.mean(0)[:2] - shelf_c[:2]
    d = d / (np.linalg.norm(d) or 1.0)
    side = np.array([d[1], -d[0]])
    extent = float(np.max(hi - lo))
    eye = target + np.r_[0.85 * extent * d + 0.75 * extent * side, 0.65 * extent]
    return eye, target


def log_static_scene(
    rec: rr.RecordingStream, root: str, spec: EnvSpec, subspace_labels: Sequence[str]
) -> None:
    """Shelf, base positions, the two annotation contexts, and their legend under
    `legend` (`subspace_labels`: one per subspace, see `style.subspace_labels`)."""
    boxes = shelf_boxes(spec.shelf)
    rec.log(
        f"{root}/shelf",
        rr.Boxes3D(
            centers=[b.center for b in boxes],
            half_sizes=[b.half for b in boxes],
            colors=[SHELF_COLOR] * len(boxes),
            fill_mode="solid",
        ),
        static=True,
    )
    bases = np.array([p[:3] for p in spec.base.poses])
    rec.log(f"{root}/bases", rr.Points3D(bases, radii=0.02, colors=(120, 120, 120)), static=True)
    status_ctx, sub_ctx = status_context(), subspace_context(list(subspace_labels))
    rec.log(f"{root}/tasks/status", status_ctx, static=True)
    rec.log(f"{root}/tasks/subspace", sub_ctx, static=True)
    log_legend(rec, f"{root}/legend", subspace_labels)


LEGEND_ROW = 1.0  # legend units between rows (2D, y down)


def legend_bounds(n_subspaces: int) -> tuple[float, float, float, float]:
    """(x_min, x_max, y_min, y_max) of the legend drawn for `n_subspaces` subspaces."""
    rows = len(STATUS_CLASSES) + n_subspaces + 1
    return (-0.6, 7.0, -0.8, rows * LEGEND_ROW - 0.2)


def log_legend(rec: rr.RecordingStream, path: str, subspace_labels: Sequence[str]) -> None:
    """A 2D legend (a Spatial2D view draws it; 3D views ignore it): one dot per status class,
    then one ring per subspace class, each with its class's text beside it. Colours are given
    explicitly: with class ids the viewer would also print each class label on its marker."""
    classes = list(STATUS_CLASSES)
    ys = LEGEND_ROW * np.arange(len(classes))
    rec.log(
        f"{path}/status",
        rr.Points2D(
            np.column_stack([np.zeros(len(ys)), ys]),
            radii=0.3,
            colors=[STATUS_CLASSES[k][1] for k in classes],
        ),
        static=True,
    )
    colors = [NO_SUBSPACE[1]] + [
        SUBSPACE_PALETTE[k % len(SUBSPACE_PALETTE)] for k in range(len(subspace_labels))
    ]
    y0 = LEGEND_ROW * len(classes)
    th = np.linspace(0, 2 * np.pi, 25)
    circle = 0.3 * np.column_stack([np.cos(th), np.sin(th)])
    rec.log(
        f"{path}/subspace",
        rr.LineStrips2D(
            [circle + (0.0, y0 + LEGEND_ROW * i) for i in range(len(colors))],
            radii=0.06,
            colors=colors,
        ),
        static=True,
    )
    texts = [STATUS_CLASSES[k][0] for k in classes] + [NO_SUBSPACE[0], *subspace_labels]
    rec.log(
        f"{path}/labels",
        rr.Points2D(
            # labels are centred on their point: this about left-aligns them at x = 0.6
            np.column_stack(
                [0.6 + 0.14 * np.array([len(t) for t in texts]), LEGEND_ROW * np.arange(len(texts))]
            ),
            radii=0.01,
            colors=(225, 225, 225),
            labels=texts,
            show_labels=True,
        ),
        static=True,
    )


def rings(centers: np.ndarray, normals: np.ndarray, radius: float = RING_RADIUS) -> list:
    """A closed circle of `radius` around each centre, in the plane normal to its normal."""
    out = []
    th = np.linspace(0, 2 * np.pi, 25)
    for c, n in zip(np.asarray(centers), np.asarray(normals), strict=True):
        n = n / np.linalg.norm(n)
        a = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(n, a)
        out.append(c + radius * (np.cos(th)[:, None] * a + np.sin(th)[:, None] * b))
    return out


def log_objects(rec: rr.RecordingStream, root: str, objects: Sequence) -> None:
    """The episode's unknown objects (boxes and cylinders)."""
    boxes = [o for o in objects if o.kind == "box"]
    cyls = [o for o in objects if o.kind == "cylinder"]
    rec.log(
        f"{root}/objects/boxes",
        rr.Boxes3D(
            centers=[o.position for o in boxes],
            sizes=[o.size for o in boxes],
            rotation_axis_angles=[_yaw(o.yaw) for o in boxes],
            colors=[OBJECT_COLOR] * len(boxes),
            fill_mode="solid",
        ),
    )
    rec.log(
        f"{root}/objects/cylinders",
        rr.Cylinders3D(
            centers=[o.position for o in cyls],
            radii=[o.size[0] for o in cyls],
            lengths=[o.size[2] for o in cyls],
            rotation_axis_angles=[_yaw(o.yaw) for o in cyls],
            colors=[OBJECT_COLOR] * len(cyls),
            fill_mode="solid",
        ),
    )


def log_pedestal(rec: rr.RecordingStream, root: str, spec: EnvSpec, base: int) -> None:
    """The pedestal under base pose `base` (nothing when the spec has none)."""
    b = spec.base
    if b.pedestal_height <= 0 or b.pedestal_radius <= 0:
        return
    x, y, z, _ = b.poses[base]
    rec.log(
        f"{root}/pedestal",
        rr.Cylinders3D(
            centers=[(x, y, z - b.pedestal_height / 2)],
            radii=[b.pedestal_radius],
            lengths=[b.pedestal_height],
            colors=[(110, 110, 120)],
            fill_mode="solid",
        ),
    )


def log_tasks(
    rec: rr.RecordingStream, root: str, poses: np.ndarray, status: np.ndarray, sub: np.ndarray
) -> None:
    """An episode's task markers: status dots, subspace rings, labels "t<i>", approach arrows."""
    pos, z = poses[:, :3, 3], poses[:, :3, 2]
    rec.log(
        f"{root}/tasks/status",
        rr.Points3D(
            pos,
            radii=TASK_RADIUS,
            class_ids=np.asarray(status, dtype=np.int64),
            show_labels=False,
        ),
    )
    rec.log(
        f"{root}/tasks/subspace",
        rr.LineStrips3D(
            rings(pos, z),
            radii=0.003,
            class_ids=[subspace_class(k) for k in sub],
            show_labels=False,
        ),
    )
    rec.log(
        f"{root}/tasks/labels",
        rr.Points3D(
            pos + LABEL_OFFSET,
            radii=0.001,
            colors=(230, 230, 230),
            labels=[f"t{i}" for i in range(len(pos))],
            show_labels=True,
        ),
    )
    rec.log(
        f"{root}/tasks/approach",
        rr.Arrows3D(origins=pos - 0.08 * z, vectors=0.08 * z, radii=0.003, colors=(90, 90, 90)),
    )


def log_status(
    rec: rr.RecordingStream, root: str, status: np.ndarray, current: int | None = None
) -> None:
    """The status classes of the task dots; task `current` highlighted (class and size)."""
    ids = np.asarray(status, dtype=np.int64).copy()
    radii = np.full(len(ids), TASK_RADIUS)
    if current is not None and 0 <= current < len(ids):
        ids[current] = CURRENT
        radii[current] = CURRENT_RADIUS
    rec.log(f"{root}/tasks/status", rr.Points3D.from_fields(class_ids=ids, radii=radii))
