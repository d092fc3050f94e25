"""Input checks shared by the baseline sequencers' array cores (RoboTSP, Cluster-RTSP, greedy).

Joint angles are treated as linear coordinates (no wrapping) and IK solutions are not
deduplicated, as in both originals. A task whose IK set is empty is never silently dropped: it is
left out of the order and listed in the result's ``unreachable``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def as_vector(x: np.ndarray, name: str, dof: int | None = None) -> np.ndarray:
    """Return ``x`` as a finite float 1-D array (of length ``dof`` if given)."""
    v = np.asarray(x, dtype=np.float64)
    if v.ndim != 1 or (dof is not None and v.shape[0] != dof):
        want = f"({dof},)" if dof is not None else "1-D"
        raise ValueError(f"{name} must have shape {want}, got {v.shape}")
    if not np.isfinite(v).all():
        raise ValueError(f"{name} must be finite")
    return v


def as_ik_sets(ik_sets: Sequence[np.ndarray], dof: int) -> list[np.ndarray]:
    """Return each IK set as a finite ``(n_i, dof)`` float array; empty sets become ``(0, dof)``."""
    out: list[np.ndarray] = []
    for i, s in enumerate(ik_sets):
        a = np.asarray(s, dtype=np.float64)
        if a.size == 0:
            out.append(np.zeros((0, dof)))
            continue
        if a.ndim == 1:
            a = a[None, :]
        if a.ndim != 2 or a.shape[1] != dof:
            raise ValueError(f"ik_sets[{i}] must have shape (n_i, {dof}), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"ik_sets[{i}] must be finite")
        out.append(a)
    return out


def split_reachable(ik: list[np.ndarray]) -> tuple[list[int], list[int]]:
    """Indices of tasks with at least one IK solution, and of those with none."""
    reachable = [i for i, s in enumerate(ik) if s.shape[0] > 0]
    unreachable = [i for i, s in enumerate(ik) if s.shape[0] == 0]
    return reachable, unreachable
