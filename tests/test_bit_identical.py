"""The decompositions are bit-identical to those of the code before the HAP core refactor.

tests/data/decomposition_digests.json holds, per reference case, a sha256 of every array that
defines the result (NaN canonicalised, dtype and shape hashed with the bytes), computed at commit
e399ff9. The UR5 grid runs by default (about a second); the other env grids and the 5 cm
user-poses lattice on the empty scene are slow (`pytest -m slow tests/test_bit_identical.py`;
`hap-gym decompose ENV --no-cache --json` is their benchmark).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from hap_gym.config.spec import load_env_spec
from hap_gym.hap.decomposition import Decomposition
from hap_gym.hap.offline import run_decomposition
from hap_gym.scene.taskspace import lattice_poses

REFERENCE = json.loads((Path(__file__).parent / "data" / "decomposition_digests.json").read_text())
ARRAYS = (
    "configs",
    "solution_index",
    "edges",
    "edge_costs",
    "edge_task_dist",
    "base_index",
    "root",
    "objective",
    "home",
    "q_avg0",
    "poses",
    "valid",
    "subspace_reachable",
)


def array_digest(a: np.ndarray) -> str:
    a = np.ascontiguousarray(a)
    if a.dtype.kind == "f":
        a = np.where(np.isnan(a), np.nan, a)  # one NaN bit pattern
    h = hashlib.sha256(f"{a.dtype.str}|{a.shape}|".encode())
    h.update(a.tobytes())
    return h.hexdigest()


def digests(dec: Decomposition) -> dict[str, str]:
    out = {name: array_digest(getattr(dec, name)) for name in ARRAYS}
    out["params_json"] = hashlib.sha256(dec.params_json.encode()).hexdigest()
    return out


def test_digest_sees_every_array_and_ignores_nan_payloads():
    a = np.array([1.0, np.nan])
    b = a.copy()
    b.view(np.uint64)[1] |= 1  # another NaN bit pattern
    assert array_digest(a) == array_digest(b)
    assert array_digest(a) != array_digest(a.astype(np.float32))
    assert array_digest(a) != array_digest(np.array([np.nextafter(1.0, 2.0), np.nan]))
    assert array_digest(np.zeros((2, 3))) != array_digest(np.zeros((3, 2)))
    assert set(REFERENCE["cases"]["bookshelf-ur5"]["digests"]) == {*ARRAYS, "params_json"}


def check(case: str) -> None:
    ref = REFERENCE["cases"][case]
    spec = load_env_spec(ref["env"])
    lattice = ref["lattice"]
    poses = None if lattice is None else lattice_poses(spec, lattice["spacing"], lattice["margin"])
    dec, _ = run_decomposition(spec, poses=poses, empty_scene=ref["empty_scene"], use_cache=False)
    sizes = [int(len(dec.mapped(k))) for k in range(dec.n_subspaces)]
    assert sizes == ref["sizes"] and dec.subspace_reachable.tolist() == ref["reachable"]
    got = digests(dec)
    differ = sorted(name for name in ref["digests"] if got[name] != ref["digests"][name])
    assert not differ, f"{case}: arrays differ from the reference: {differ}"


def test_ur5_grid_is_bit_identical():
    check("bookshelf-ur5")


@pytest.mark.slow
@pytest.mark.parametrize(
    "case", ["bookshelf-sawyer", "bookshelf-ur5-mobile", "bookshelf-ur5-lattice-5cm-empty"]
)
def test_other_references_are_bit_identical(case):
    check(case)
