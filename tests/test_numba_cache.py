"""numba's cache directory follows the source of every kernel module (no stale cross-module
code)."""

from __future__ import annotations

import os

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
