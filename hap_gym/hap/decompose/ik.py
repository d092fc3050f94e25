"""The IK solution sets: the caller's CSR input (:class:`IKSet`) and the internal tables the
kernels search (`kernels.IKTables`), built once per decomposition by :func:`build_ik`."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from hap_gym.hap.decompose.kernels import IKTables
from hap_gym.hap.decompose.twins import group_twins, segment_classes, twin_tables

__all__ = ["IKSet", "as_ikset", "build_ik"]


class IKSet(NamedTuple):
    """IK solutions of all N nodes as CSR: node n owns ``solutions[offsets[n]:offsets[n + 1]]``.

    ``twin_group`` (optional, (S,) int): solutions of the same node with equal id differ only by
    multiples of 2π per joint (checked to 1e-6 turns). The core then checks one segment per class
    of segments that are the same motion shifted by a common 2π vector and gives the verdict to
    every member. Pass it only if ``segments_free`` is invariant to such shifts: true for a
    collision checker of revolute joints (forward kinematics is 2π-periodic; both segments stay
    inside the joint-limit box because their endpoints are valid solutions and the box is convex).
    Maps from twin root solutions are *not* merged: joint limits make the candidate sets of a
    shifted run differ in general, so such runs may legitimately produce different maps.
    """

    solutions: np.ndarray
    offsets: np.ndarray
    twin_group: np.ndarray | None = None


def as_ikset(x: Any, where: str) -> IKSet:
    """``x`` as an `IKSet` (it may be a (solutions, offsets[, twin_group]) tuple)."""
    if isinstance(x, IKSet):
        return x
    if isinstance(x, tuple) and len(x) in (2, 3):
        return IKSet(*x)
    raise ValueError(f"{where}: expected IKSet or (solutions, offsets[, twin_group])")


def build_ik(ik_sets: Any, n: int) -> tuple[IKTables, bool]:
    """The validated `IKTables` of one IK set over ``n`` nodes, or of a list of them (one per base
    pose), and whether it was a list (the mobile variant)."""
    mobile = isinstance(ik_sets, list)
    sets = (
        [as_ikset(s, f"ik_sets[{i}]") for i, s in enumerate(ik_sets)]
        if mobile
        else [as_ikset(ik_sets, "ik_sets")]
    )
    if not sets:
        raise ValueError("ik_sets: the mobile variant needs at least one base pose")
    dof = None
    sols_l, ptr_l, node_l, base_l, grp_l = [], [], [], [], []
    any_twins = any(s.twin_group is not None for s in sets)
    offset = 0
    gid_offset = 0
    for b, s in enumerate(sets):
        sols = np.asarray(s.solutions, dtype=np.float64)
        offs = np.asarray(s.offsets)
        if sols.ndim != 2 or sols.shape[1] == 0:
            raise ValueError(f"ik set {b}: solutions must be (S, dof), got {sols.shape}")
        if dof is None:
            dof = sols.shape[1]
        elif sols.shape[1] != dof:
            raise ValueError(f"ik set {b}: dof {sols.shape[1]} differs from {dof}")
        if not np.all(np.isfinite(sols)):
            raise ValueError(f"ik set {b}: solutions must be finite")
        if offs.shape != (n + 1,) or not np.issubdtype(offs.dtype, np.integer):
            raise ValueError(f"ik set {b}: offsets must be ({n + 1},) integer, got {offs.shape}")
        offs = offs.astype(np.int64)
        if offs[0] != 0 or offs[-1] != len(sols) or np.any(np.diff(offs) < 0):
            raise ValueError(f"ik set {b}: offsets must rise from 0 to S={len(sols)}")
        node = np.repeat(np.arange(n, dtype=np.int64), np.diff(offs))
        sols_l.append(sols)
        ptr_l.append(offs + offset)
        node_l.append(node)
        base_l.append(np.full(len(sols), b, dtype=np.int64))
        if any_twins:
            tg = np.arange(len(sols)) if s.twin_group is None else np.asarray(s.twin_group)
            if tg.shape != (len(sols),) or not np.issubdtype(tg.dtype, np.integer):
                raise ValueError(f"ik set {b}: twin_group must be (S,) integer")
            tg = tg.astype(np.int64)
            order = np.lexsort((tg, node))
            change = np.ones(len(order), dtype=bool)
            change[1:] = (np.diff(node[order]) != 0) | (np.diff(tg[order]) != 0)
            local = np.empty(len(order), dtype=np.int64)
            local[order] = np.cumsum(change) - 1
            grp_l.append(local + gid_offset)
            gid_offset += int(local.max()) + 1 if len(local) else 0
        offset += len(sols)
    ext_sols = np.concatenate(sols_l)
    sol_node = np.concatenate(node_l)
    sol_base = np.concatenate(base_l)
    block = sol_base * n + sol_node
    spread = np.zeros(dof)
    if len(ext_sols):
        c = np.maximum(np.bincount(block, minlength=n * len(sets)), 1)
        for j in range(dof):
            m = np.bincount(block, ext_sols[:, j], minlength=n * len(sets))
            spread[j] = np.abs(ext_sols[:, j] - (m / c)[block]).mean()
    sort_joint = int(np.argmax(spread))
    ext = np.lexsort((np.arange(len(ext_sols)), ext_sols[:, sort_joint], block)).astype(np.int64)
    all_sols = np.ascontiguousarray(ext_sols[ext])
    twins = None
    if any_twins:
        group = np.concatenate(grp_l).astype(np.int64)[ext]
        twins = group_twins(all_sols, group, gid_offset)
    ik = IKTables(
        sols=all_sols,
        sol_ptr=np.stack(ptr_l),
        sol_node=sol_node,
        sol_base=sol_base,
        ext=ext,
        key0=np.ascontiguousarray(all_sols[:, sort_joint]),
        sort_joint=sort_joint,
        has_twins=twins is not None,
        group=twins.group if twins is not None else np.arange(len(all_sols), dtype=np.int64),
        cls=segment_classes(len(all_sols), dof, twins),
        tw=twin_tables(all_sols, twins, sol_node, sol_base, n, len(sets)),
    )
    return ik, mobile
