"""numba's cache directory follows the source of every kernel module (no stale cross-module
code)."""

from __future__ import annotations

import os
from pathlib import Path

import numba
import pytest

import hap_gym  # noqa: F401  (configures the cache on import)
from hap_gym.util import numba_cache as nc


def test_importing_hap_gym_points_numba_at_the_current_sources():
    names = {p.relative_to(nc._PKG).as_posix() for p in nc.kernel_sources()}
    assert {
        "scene/geometry.py",
        "hap/decompose/hashset.py",
        "hap/decompose/kernels.py",
        "hap/decompose/lazy.py",
        "hap/decompose/twins.py",
        "motion/rrt.py",
        "motion/trajopt.py",
    } <= names
    assert "hap/decompose/alg1.py" not in names  # no kernel: editing it keeps the cache
    if nc.active is None:
        pytest.skip("NUMBA_CACHE_DIR is set by the user")
    assert nc.active.name == nc.source_hash()
    assert numba.config.CACHE_DIR == os.environ["NUMBA_CACHE_DIR"] == str(nc.active)


def test_editing_any_kernel_module_changes_the_directory(tmp_path, monkeypatch):
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("@njit\ndef f(): pass\n")
    b.write_text("@njit\ndef g(): pass\n")
    monkeypatch.setattr(nc, "_PKG", tmp_path)
    before = nc.source_hash()
    b.write_text("@njit\ndef g(): return 1\n")  # a helper another kernel calls changed
    assert nc.source_hash() != before


def _bundle_classes(t) -> set[type]:
    """The NamedTuple classes inside a numba type (nested tuples included)."""
    out = {t.instance_class} if isinstance(t, numba.types.BaseNamedTuple) else set()
    for sub in getattr(t, "types", ()) if isinstance(t, numba.types.BaseTuple) else ():
        out |= _bundle_classes(sub)
    return out


def test_kernel_argument_bundles_are_defined_in_hashed_modules():
    """numba keys a cached kernel by a NamedTuple argument's class and field types, not its field
    names: a bundle defined outside the hashed modules could swap two fields of one type without
    a new cache directory, and stale code would load. Checked on every kernel compiled so far,
    after a small decomposition that runs the core's kernels (twin tables on, some segments
    blocked, early stops)."""
    import sys

    import numpy as np
    from hap_params import toy_params

    from hap_gym.hap.decompose import IKSet, decompose, radius_edges

    rng = np.random.default_rng(0)
    pos = np.column_stack([rng.uniform(0, 1, (60, 2)), np.zeros(60)])
    base = rng.uniform(-1, 1, (60, 2))
    sols = np.stack([base, base - [2 * np.pi, 0]], axis=1).reshape(-1, 2)
    ik = IKSet(sols, np.arange(0, 121, 2), np.zeros(120, dtype=np.int64))
    params = toy_params(epsilon=2.0, edge_radius=0.3, num_roots=2, max_subspaces=2, zeta=None)
    short = lambda qa, qb: np.abs(qa - qb).max(axis=1) < 0.6  # noqa: E731
    dec = decompose(pos, ik, radius_edges(pos, 0.3), short, params)
    assert dec.n_subspaces >= 1 and dec.stats["blocked_pairs"] > 0
    hashed = {p.resolve() for p in nc.kernel_sources()}
    kernels = {
        id(obj): obj
        for name, mod in list(sys.modules.items())
        if name.startswith("hap_gym.")
        for obj in vars(mod).values()
        if isinstance(obj, numba.core.registry.CPUDispatcher)
    }
    seen, bad = set(), []
    for k in kernels.values():
        for cls in set().union(*(_bundle_classes(t) for sig in k.signatures for t in sig)):
            seen.add(cls.__name__)
            where = Path(sys.modules[cls.__module__].__file__).resolve()
            if where not in hashed:
                bad.append(f"{k.py_func.__module__}.{k.__name__} takes {cls.__name__} ({where})")
    assert {"Graph", "IKTables", "Costs", "RunRows", "Scratch", "HashTable"} <= seen
    assert not bad, "\n".join(bad)


def test_configure_keys_the_directory_and_prunes_old_versions(tmp_path, monkeypatch):
    monkeypatch.setattr(nc, "active", None)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("HAP_GYM_CACHE", str(tmp_path))
    monkeypatch.setattr(numba.config, "CACHE_DIR", numba.config.CACHE_DIR)
    root = tmp_path / "numba"
    for i in range(5):
        (root / f"old{i}").mkdir(parents=True)
        os.utime(root / f"old{i}", (i, i))
    path = nc.configure()
    assert path == root / nc.source_hash() and path.is_dir()
    assert os.environ["NUMBA_CACHE_DIR"] == str(path) == numba.config.CACHE_DIR
    assert sorted(d.name for d in root.iterdir()) == sorted(["old3", "old4", path.name])
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    assert nc.configure() is None  # the user's choice wins


def test_self_collision_pairs_are_kept_on_disk_and_match_a_fresh_analysis(
    ur5_world, tmp_path, monkeypatch
):
    from hap_gym.scene import self_collision
    from hap_gym.scene.world import World

    monkeypatch.setenv("HAP_GYM_CACHE", str(tmp_path))
    self_collision.forget()
    with World(ur5_world.spec) as w:  # analyses and writes the file
        first = w.self_collision
    assert len(list((tmp_path / "self-collision").glob("ur5-*.json"))) == 1
    self_collision.forget()  # so the file is read
    with World(ur5_world.spec) as w:
        loaded = w.self_collision
        fresh = self_collision.analyse(w.arm, w.lower, w.upper)
        assert loaded == first == fresh and len(loaded.checked) > 0
