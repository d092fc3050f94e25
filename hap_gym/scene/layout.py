"""The bookshelf scene as plain geometry, without a simulator: the shelf's boxes and cells, the
unknown objects on its boards, the pedestal under the arm.

The PyBullet world (`hap_gym.scene.world`), the compiled geometry model, the task samplers and
the plots all build from these; none of them needs PyBullet to read the layout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hap_gym.config.spec import BaseSpec, ShelfSpec


@dataclass(frozen=True)
class Box:
    """An axis-aligned box obstacle: centre and half extents (world frame)."""

    center: tuple[float, float, float]
    half: tuple[float, float, float]


@dataclass(frozen=True)
class UnknownObject:
    """An object on a board: kind 'box' (size = full x, y, z) or 'cylinder' (radius, -, height)."""

    kind: str
    position: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0


#: the kinds `UnknownObject.kind` may take
OBJECT_KINDS = ("box", "cylinder")

#: the floor slab under the scene (when the spec asks for a floor)
FLOOR = Box((0.0, 0.0, -0.01), (5.0, 5.0, 0.01))


def shelf_boxes(shelf: ShelfSpec) -> list[Box]:
    """Boards, sides, dividers and back of the bookshelf, open towards -x."""
    t, w, d, h = shelf.thickness, shelf.width, shelf.depth, shelf.height
    x0, y0, z0 = shelf.front_x, shelf.center_y, shelf.bottom_z
    cx = x0 + d / 2
    boxes = []
    for i in range(shelf.rows + 1):
        z = z0 + i * (h - t) / shelf.rows + t / 2
        boxes.append(Box((cx, y0, z), (d / 2, w / 2, t / 2)))
    for j in range(shelf.columns + 1):
        y = y0 - w / 2 + t / 2 + j * (w - t) / shelf.columns
        boxes.append(Box((cx, y, z0 + h / 2), (d / 2, t / 2, h / 2)))
    boxes.append(Box((x0 + d + t / 2, y0, z0 + h / 2), (t / 2, w / 2, h / 2)))
    if z0 > 1e-6:  # a plinth under the shelf down to the floor
        boxes.append(Box((cx, y0, z0 / 2), (d / 2, w / 2, z0 / 2)))
    return boxes


def shelf_cells(shelf: ShelfSpec) -> list[tuple[np.ndarray, np.ndarray]]:
    """Inner (lo, hi) corners of every cell."""
    t, w, d, h = shelf.thickness, shelf.width, shelf.depth, shelf.height
    cells = []
    row_h = (h - t) / shelf.rows
    col_w = (w - t) / shelf.columns
    for i in range(shelf.rows):
        for j in range(shelf.columns):
            lo = np.array(
                [
                    shelf.front_x,
                    shelf.center_y - w / 2 + t + j * col_w,
                    shelf.bottom_z + t + i * row_h,
                ]
            )
            hi = np.array([shelf.front_x + d, lo[1] + col_w - t, lo[2] + row_h - t])
            cells.append((lo, hi))
    return cells


def scene_boxes(shelf: ShelfSpec, with_shelf: bool = True) -> list[Box]:
    """The static boxes of the scene: the shelf's (unless `with_shelf` is false) and the floor
    if the spec has one."""
    boxes = shelf_boxes(shelf) if with_shelf else []
    if shelf.floor:
        boxes.append(FLOOR)
    return boxes


def has_pedestal(base: BaseSpec) -> bool:
    """Does the arm stand on a pedestal (a cylinder of positive height and radius)?"""
    return base.pedestal_height > 0 and base.pedestal_radius > 0


def pedestal_center(base: BaseSpec, index: int) -> tuple[float, float, float]:
    """Centre of the pedestal under base pose `index`: it reaches from the floor to the base."""
    x, y, z, _ = base.poses[index]
    return (x, y, z - base.pedestal_height / 2)
