"""What the motion pipeline needs from a world, and what it uses when a world offers more.

`CollisionModel` is required: joint limits, batched validity, signed distances with joint
gradients (the PyBullet `World`, the compiled `GeometryModel`, the toy point robot of the tests).
Three capabilities are optional, each a protocol of its own, asked for through the functions
below rather than by concrete type:

- `FastChecker`: the model has a cheaper twin (`fast_checker`) for planning (the world's
  compiled geometry); the returned trajectory is still checked by the model itself.
- `PathChecker`: the model checks a whole polyline in one call (`path_free`).
- `CompiledModel`: the model hands its geometry to compiled planners as arrays
  (`kernel_args()`, a `GeometryKernel`), so that RRT-Connect can run entirely in numba.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:  # numba and pinocchio are not needed to use the protocols
    from hap_gym.scene.geometry import GeometryKernel


@runtime_checkable
class CollisionModel(Protocol):
    """What the motion pipeline needs from a world: joint limits, validity and signed distances."""

    dof: int
    lower: np.ndarray
    upper: np.ndarray

    def are_valid(self, Q: np.ndarray) -> np.ndarray:
        """(B, dof) → bool (B,): within limits and collision-free."""
        ...

    def distance_terms(
        self, Q: np.ndarray, margin: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rows for pairs closer than `margin` at waypoints Q (T, dof): waypoint index (M,),
        signed distance (M,) (negative = penetration), d distance / d q (M, dof)."""
        ...


@runtime_checkable
class FastChecker(Protocol):
    """A model with a cheaper twin of itself for planning (the same shapes, compiled)."""

    @property
    def fast_checker(self) -> CollisionModel: ...


@runtime_checkable
class PathChecker(Protocol):
    """A model that checks a polyline in one call."""

    def path_free(self, path: np.ndarray, resolution: float) -> bool:
        """Is every configuration along the polyline, no more than `resolution` apart in any
        joint, within the limits and collision-free?"""
        ...


@runtime_checkable
class CompiledModel(CollisionModel, PathChecker, Protocol):
    """A model whose validity compiled planners evaluate themselves (`hap_gym.motion.rrt`)."""

    def kernel_args(self) -> GeometryKernel:
        """The model now (base pose, obstacles) as the arrays of `hap_gym.scene.geometry`'s
        kernels."""
        ...


#: (model class, capability) -> does the class offer it: a runtime protocol check costs tens of
#: microseconds, and models of one class offer the same capabilities
_OFFERS: dict[tuple[type, type], bool] = {}


def offers(model: object, capability: type) -> bool:
    """`isinstance(model, capability)` for the capability protocols above, decided once per
    model class."""
    key = (type(model), capability)
    known = _OFFERS.get(key)
    if known is None:
        known = _OFFERS[key] = isinstance(model, capability)
    return known


def planning_model(model: CollisionModel) -> CollisionModel:
    """The model planners query: its `fast_checker` if it has one, else the model itself."""
    return model.fast_checker if offers(model, FastChecker) else model


def path_checker(model: CollisionModel) -> PathChecker | None:
    """The model as a `PathChecker`, or None if it is not one."""
    return model if offers(model, PathChecker) else None


def compiled(model: CollisionModel) -> CompiledModel | None:
    """The model as a `CompiledModel`, or None if it is not one."""
    return model if offers(model, CompiledModel) else None
