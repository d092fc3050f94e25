"""Open-addressing hash sets of non-negative int64 keys that numba kernels read and write.

A power-of-two table, -1 = empty slot, Fibonacci hashing. :class:`KeySet` is the growable
Python owner; kernels take its storage as a :class:`HashTable` and call :func:`hs_contains` /
:func:`hs_insert`. The segment verdicts of the lazy collision checks live in two of them.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

__all__ = ["HashTable", "KeySet", "hs_contains", "hs_insert"]


class HashTable(NamedTuple):
    """A `KeySet`'s storage as kernels read it: open-addressing table, log2 of its size."""

    table: np.ndarray  # (2**bits,) int64, -1 = empty slot
    bits: int


@njit(cache=True, nogil=True)
def _hs_slot(key, bits):
    h = np.uint64(key) * np.uint64(11400714819323198485)
    return np.int64(h >> np.uint64(64 - bits))


@njit(cache=True, nogil=True)
def hs_contains(table, bits, key):
    mask = table.shape[0] - 1
    i = _hs_slot(key, bits)
    while True:
        v = table[i]
        if v == key:
            return True
        if v == -1:
            return False
        i = (i + 1) & mask


@njit(cache=True, nogil=True)
def hs_insert(table, bits, key):
    mask = table.shape[0] - 1
    i = _hs_slot(key, bits)
    while True:
        v = table[i]
        if v == key:
            return False
        if v == -1:
            table[i] = key
            return True
        i = (i + 1) & mask


@njit(cache=True)
def _hs_insert_many(table, bits, keys):
    added = 0
    for k in keys:
        added += hs_insert(table, bits, k)
    return added


class KeySet:
    """Growable hash set of int64 keys usable from numba kernels (``table``, ``bits``)."""

    def __init__(self) -> None:
        self.bits = 4
        self.table = np.full(1 << self.bits, -1, dtype=np.int64)
        self.count = 0

    def add(self, keys: np.ndarray) -> None:
        if keys.size == 0:
            return
        need = 2 * (self.count + keys.size)
        if need > self.table.shape[0]:
            old = self.table[self.table >= 0]
            self.bits = max(4, int(need).bit_length())
            self.table = np.full(1 << self.bits, -1, dtype=np.int64)
            self.count = _hs_insert_many(self.table, self.bits, old)
        self.count += _hs_insert_many(self.table, self.bits, keys)

    @property
    def view(self) -> HashTable:
        """The current storage for kernels (re-read after `add`: it may reallocate)."""
        return HashTable(self.table, self.bits)
