"""Colours, annotation classes and legends shared by the traces: one visual channel per meaning.

Task status is the colour of a task's dot (class ids = `sequencing.problem` statuses plus
`CURRENT` for the target of the segment being executed); the HAP subspace is the colour of a
ring around it (class id = subspace + 1, 0 = no subspace). The two palettes share no colour, and
neither uses the seed orange or the failure red except "failed" itself."""

from __future__ import annotations

import rerun as rr

from hap_gym.sequencing.problem import DONE, FAILED, PENDING

CURRENT = 9  # status class of the task the robot is moving to

STATUS_CLASSES: dict[int, tuple[str, tuple[int, int, int]]] = {
    PENDING: ("pending", (215, 215, 215)),
    DONE: ("done", (40, 190, 70)),
    FAILED: ("failed", (235, 30, 30)),
    CURRENT: ("current target", (255, 215, 0)),
}
SUBSPACE_PALETTE = [
    (31, 119, 180),
    (160, 100, 220),
    (23, 190, 207),
    (227, 119, 194),
    (140, 86, 75),
    (100, 110, 255),
    (188, 189, 34),
    (0, 128, 128),
    (120, 60, 160),
    (250, 160, 200),
]
NO_SUBSPACE = ("no subspace", (70, 70, 70))

AGENT_COLORS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189)]
SHELF_COLOR = (194, 153, 107)
OBJECT_COLOR = (51, 140, 77)
LINK_COLOR = (153, 166, 191)
TOOL_COLOR = (90, 90, 100)
PATH_COLOR = (30, 144, 255)
SEED_COLOR = (255, 140, 0)
FAILURE_COLOR = STATUS_CLASSES[FAILED][1]


def status_context() -> rr.AnnotationContext:
    """Class id -> label and colour of the task status dots."""
    return rr.AnnotationContext(
        [rr.ClassDescription(info=(k, name, color)) for k, (name, color) in STATUS_CLASSES.items()]
    )


def subspace_class(k: int) -> int:
    """The ring class of subspace k (-1: none)."""
    return int(k) + 1


def subspace_labels(sizes: list[int], reachable: list[bool] | None = None) -> list[str]:
    """Legend text of each subspace: "S<k> (<poses>)", marked when no motion from home reaches
    it (the decomposition's `subspace_reachable` stat)."""
    out = []
    for k, n in enumerate(sizes):
        cut = reachable is not None and k < len(reachable) and not reachable[k]
        out.append(f"S{k} ({n} poses{', unreachable' if cut else ''})")
    return out


def subspace_context(labels: list[str]) -> rr.AnnotationContext:
    """Class id -> label and colour of the subspace rings (class 0: no subspace)."""
    infos = [rr.ClassDescription(info=(0, *NO_SUBSPACE))]
    for k, label in enumerate(labels):
        color = SUBSPACE_PALETTE[k % len(SUBSPACE_PALETTE)]
        infos.append(rr.ClassDescription(info=(subspace_class(k), label, color)))
    return rr.AnnotationContext(infos)
