"""2π twins: solutions of a node that differ by multiples of 2π per joint (`IKSet.twin_group`).

Two uses. Segment classes (:func:`segment_classes`): segments that are the same motion shifted by
a common 2π vector share one class key (`kernels.pair_key`), so the lazy checks test one segment
per class. Twin tables (:func:`twin_tables`): per group, the distinct values of each joint and the
member holding each combination, so the kernel finds an unmapped node's candidates per group
instead of scanning its solutions.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from hap_gym.hap.decompose.kernels import SegmentClasses, TwinTables

__all__ = ["TwinGroups", "group_twins", "segment_classes", "twin_tables"]

_TWO_PI = 2.0 * math.pi
_TWIN_TABLE_MAX = 4096  # members per twin group the tables allow (product of per-joint values)


class TwinGroups(NamedTuple):
    """The twin groups of all solutions (internal order): group id (S,), CSR pointer of the
    groups (G + 1,), the members of each group in order (S,), and each solution's 2π shift
    (S, dof) from its group's representative (first member)."""

    group: np.ndarray
    ptr: np.ndarray
    members: np.ndarray
    shift: np.ndarray


def group_twins(sols: np.ndarray, group: np.ndarray, n_groups: int) -> TwinGroups:
    """`TwinGroups` of the solutions ``sols`` (S, dof) with twin group ids ``group`` (S,) in
    [0, n_groups); a ValueError if two members of a group differ by other than 2π multiples."""
    order = np.argsort(group, kind="stable")
    gptr = np.zeros(n_groups + 1, dtype=np.int64)
    np.cumsum(np.bincount(group, minlength=n_groups), out=gptr[1:])
    rep = order[gptr[:-1]]
    shift = np.empty(sols.shape, dtype=np.int64)
    if not _twin_shifts(sols, group, rep, shift):
        raise ValueError("twin_group: solutions sharing a group must differ by multiples of 2π")
    return TwinGroups(group, gptr, order.astype(np.int64), shift)


@njit(cache=True)
def _twin_shifts(sols, group, rep, shift):
    """shift = rint((sols − sols[rep of group]) / 2π) per joint; False if some difference is off a
    multiple of 2π by more than 1e-6 turns (the numpy expression it replaces, element-wise)."""
    for i in range(sols.shape[0]):
        r = rep[group[i]]
        for j in range(sols.shape[1]):
            k = (sols[i, j] - sols[r, j]) / _TWO_PI
            shift[i, j] = np.int64(np.rint(k))
            if abs(k - np.rint(k)) > 1e-6:
                return False
    return True


@njit(cache=True)
def _shift_ranks(shift, group, n_groups, rank, counts):
    """rank = shift − the group's lowest shift, counts = highest − lowest + 1, per joint."""
    dof = shift.shape[1]
    lo = np.full((n_groups, dof), np.iinfo(np.int64).max)
    hi = np.full((n_groups, dof), np.iinfo(np.int64).min)
    for i in range(shift.shape[0]):
        g = group[i]
        for j in range(dof):
            lo[g, j] = min(lo[g, j], shift[i, j])
            hi[g, j] = max(hi[g, j], shift[i, j])
    for i in range(shift.shape[0]):
        for j in range(dof):
            rank[i, j] = shift[i, j] - lo[group[i], j]
    for g in range(n_groups):
        for j in range(dof):
            counts[g, j] = hi[g, j] - lo[g, j] + 1


@njit(cache=True)
def _fill_twin_tables(sols, group, rep, rank, gstride, gval, gtab):
    """Fill `twin_tables`' gval (padding: the group representative's value) and gtab; False if
    two members of a group share a shift but not a value, or share a cell."""
    dof = sols.shape[1]
    for g in range(gval.shape[0]):
        for j in range(dof):
            for c in range(gval.shape[2]):
                gval[g, j, c] = sols[rep[g], j]
    for i in range(sols.shape[0]):
        g = group[i]
        cell = 0
        for j in range(dof):
            gval[g, j, rank[i, j]] = sols[i, j]
            cell += rank[i, j] * gstride[j]
        if gtab[g, cell] >= 0:
            return False
        gtab[g, cell] = i
    for i in range(sols.shape[0]):
        for j in range(dof):
            if gval[group[i], j, rank[i, j]] != sols[i, j]:
                return False
    return True


def twin_tables(
    sols: np.ndarray,
    twins: TwinGroups | None,
    sol_node: np.ndarray,
    sol_base: np.ndarray,
    n: int,
    n_bases: int,
) -> TwinTables:
    """Tables that let the kernel find an unmapped node's candidates per twin group instead of
    scanning them: ``gval`` (G, dof, W) the distinct values (exact) of each group in each joint,
    ``gcnt`` (dof,) their count W_j (fewer are padded by repeating the first), ``gtab`` (G, P) the
    member holding each combination of values (index Σ c_j · gstride_j), ``grp_ptr`` (B, N + 1)
    the groups of each node. Built only when every group is the full product of its per-joint
    values (true for 2π twins within a joint-limit box), else ``on`` is False."""
    dof = sols.shape[1]
    none = TwinTables(
        on=False,
        gval=np.zeros((1, dof, 1)),
        gcnt=np.ones(dof, np.int64),
        gtab=np.zeros((1, 1), np.int64),
        gstride=np.zeros(dof, np.int64),
        grp_ptr=np.zeros((n_bases, n + 1), dtype=np.int64),
    )
    if twins is None or len(sols) == 0:
        return none
    group, gptr, gmem, shift = twins
    G = len(gptr) - 1
    # a member's value in joint j is told apart by its 2π shift: rank it among its group's shifts
    rank = np.empty_like(shift)
    counts = np.empty((G, dof), dtype=np.int64)
    _shift_ranks(shift, group, G, rank, counts)
    gcnt = counts.max(axis=0)
    P = int(np.prod(gcnt))
    if P > _TWIN_TABLE_MAX or not np.array_equal(np.prod(counts, axis=1), np.diff(gptr)):
        return none
    gval = np.empty((G, dof, int(gcnt.max())))
    gstride = np.concatenate([[1], np.cumprod(gcnt[:-1])]).astype(np.int64)
    gtab = np.full((G, P), -1, dtype=np.int64)
    if not _fill_twin_tables(sols, group, gmem[gptr[:-1]], rank, gstride, gval, gtab):
        return none  # members of equal shift differ in value, or a repeated member
    rep = gmem[gptr[:-1]]
    gkey = sol_base[rep] * n + sol_node[rep]  # ascending: groups are numbered per base, node
    grp_ptr = np.stack([np.searchsorted(gkey, b * n + np.arange(n + 1)) for b in range(n_bases)])
    return TwinTables(
        on=True,
        gval=gval,
        gcnt=gcnt,
        gtab=gtab,
        gstride=gstride,
        grp_ptr=grp_ptr.astype(np.int64),
    )


def segment_classes(n_sols: int, dof: int, twins: TwinGroups | None) -> SegmentClasses:
    """(gc, n_groups, span) for `kernels.pair_key`: gc[s] = (twin group, shift code) of solution
    s. A solution's 2π shift vector relative to its group's representative (digits in
    [lo, hi]) is coded in base 2(hi − lo) + 1, so the code difference of two solutions spells
    their shift difference uniquely (balanced digits); without twins every solution is its own
    group and the code is 0."""
    if twins is None:
        gc = np.zeros((n_sols, 2), dtype=np.int64)
        gc[:, 0] = np.arange(n_sols)
        return SegmentClasses(gc, max(n_sols, 1), 1)
    group, _, _, shift = twins
    n_groups = int(group.max()) + 1 if len(group) else 1
    width = int(shift.max() - shift.min()) if shift.size else 0
    base = 2 * width + 1
    span = base**dof
    if n_groups * n_groups * span >= 2**62:
        raise ValueError("too many solutions and twin groups for 64-bit segment keys")
    gc = np.stack([group, shift @ (base ** np.arange(dof, dtype=np.int64))], axis=1)
    return SegmentClasses(np.ascontiguousarray(gc, dtype=np.int64), n_groups, span)
