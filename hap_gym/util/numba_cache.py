"""Where numba keeps hap-gym's compiled kernels: one directory per version of their source.

numba's `cache=True` checks each function's own source file, not the modules whose kernels it
calls: a kernel in `motion/rrt.py` kept running the old `geometry.py` helpers it was compiled
with after those changed (a benchmark once timed that stale code). So the cache directory is
keyed by a hash of every package module that defines compiled kernels: editing any of them
starts a fresh cache (one recompilation, about 30-40 s), and nothing stale can be loaded.
The modules are found by their `@njit` / `@jit` decorator lines, so a new kernel module joins the
key by itself. What kernels read from elsewhere must live in such a module too: the NamedTuple
bundles they take (numba keys a cached kernel by a bundle's class and field types, not its field
names; tests/test_numba_cache.py checks every compiled kernel's) and the constants they use.

The directory is `$HAP_GYM_CACHE/numba/<hash>` (default `~/.cache/hap-gym`); the newest few are
kept. A `NUMBA_CACHE_DIR` set by the user wins.

A fresh directory means the next minute goes to compiling: the first compile then prints one
status line (`hap_gym.util.status`) with an estimate, the total of the last fresh compile
(`numba/last-compile.json`, written at exit), so a cold first run does not sit silent.
"""

from __future__ import annotations

import atexit
import hashlib
import importlib.abc
import importlib.util
import json
import os
import re
import shutil
import sys
import time
import warnings
from pathlib import Path

from hap_gym.util.paths import CacheRootError, cache_root
from hap_gym.util.status import status

_PKG = Path(__file__).resolve().parent.parent  # the hap_gym package
KEEP = 3  # cache versions kept (a branch switch back and forth should not recompile)
active: Path | None = None  # the directory `configure` chose (None: not configured, or the user's)
fresh = False  # `active` held no compiled kernel when configured


_KERNEL = re.compile(r"^\s*@(numba\.)?n?jit\b", re.MULTILINE)  # a decorator line, not a mention


def kernel_sources() -> list[Path]:
    """The package's modules that define numba kernels."""
    return sorted(p for p in _PKG.rglob("*.py") if _KERNEL.search(p.read_text(encoding="utf-8")))


def source_hash() -> str:
    h = hashlib.sha256()
    for p in kernel_sources():
        h.update(p.relative_to(_PKG).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def configure() -> Path | None:
    """Point numba at the cache directory of the current kernel sources (before any kernel
    module is imported); returns it, or None when the user set `NUMBA_CACHE_DIR` (or no cache
    folder is usable: numba then compiles without caching). A fresh directory (no compiled
    kernel in it yet) gets a status line at the first compile (see `announce_compiles`)."""
    global active, fresh
    user_dir = os.environ.get("NUMBA_CACHE_DIR")
    try:
        root = cache_root() / "numba"
    except CacheRootError as e:
        if not user_dir:
            warnings.warn(f"{e}; numba kernels are compiled on every run", stacklevel=2)
        active = None
        return None
    path = root / source_hash()
    # the user's directory wins; the one a parent process running hap_gym exported (a
    # subprocess env, a pytest-xdist worker) is this very path and is not the user's
    if user_dir and user_dir != str(path):
        active = None
        return None
    os.environ["NUMBA_CACHE_DIR"] = str(path)
    active = path
    if "numba" in sys.modules:  # imported before hap_gym: numba read its config already
        sys.modules["numba"].config.CACHE_DIR = str(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        os.utime(path)
        _prune(root, keep=KEEP)
    except OSError:
        pass  # a read-only home: numba then falls back to not caching, with its own warning
    fresh = next(path.rglob("*.nbi"), None) is None
    announce_compiles()
    return path


#: seconds of compiling that make a run worth recording as the estimate for the next fresh cache
_RECORD_MIN_S = 5.0
_compile = {"depth": 0, "t0": 0.0, "total": 0.0, "announced": False, "listening": False}


def _estimate_file() -> Path | None:
    return None if active is None else active.parent / "last-compile.json"


def _estimate() -> str:
    f = _estimate_file()
    try:
        s = float(json.loads(f.read_text())["seconds"]) if f is not None else None
    except (OSError, ValueError, KeyError, TypeError):
        s = None
    return f"about {s:.0f} s last time" if s else "about 30-60 s on 2 cores"


def _on_compile(start: bool) -> None:
    c = _compile
    if start:
        c["depth"] += 1
        if c["depth"] == 1:
            c["t0"] = time.perf_counter()
        if not c["announced"]:
            c["announced"] = True
            status(
                f"compiling numba kernels for this version of the source ({_estimate()}, once; "
                f"cached in {active})"
            )
    else:
        c["depth"] = max(0, c["depth"] - 1)
        if c["depth"] == 0:
            c["total"] += time.perf_counter() - c["t0"]


def _record_compile_time() -> None:
    f = _estimate_file()
    if f is None or _compile["total"] < _RECORD_MIN_S:
        return
    try:
        f.write_text(json.dumps({"seconds": round(_compile["total"], 1)}))
    except OSError:
        pass  # only an estimate for next time


def _listen() -> None:
    """Register the compile listener with numba (which is imported by now)."""
    from numba.core import event

    class Listener(event.Listener):
        def on_start(self, ev: event.Event) -> None:
            _on_compile(True)

        def on_end(self, ev: event.Event) -> None:
            _on_compile(False)

    event.register("numba:compile", Listener())
    atexit.register(_record_compile_time)


class _AfterNumbaImport(importlib.abc.MetaPathFinder):
    """Runs `_listen` right after `import numba` finishes (hap_gym does not import numba
    itself: `--help` stays fast). It finds numba's spec as usual and wraps its loader."""

    def find_spec(self, fullname, path, target=None):  # noqa: ANN001  (the finder protocol)
        if fullname != "numba":
            return None
        sys.meta_path[:] = [f for f in sys.meta_path if f is not self]
        spec = importlib.util.find_spec("numba")
        if spec is None or spec.loader is None:
            return spec
        spec.loader = _ThenListen(spec.loader)
        return spec


class _ThenListen(importlib.abc.Loader):
    def __init__(self, inner: importlib.abc.Loader) -> None:
        self._inner = inner

    def create_module(self, spec):  # noqa: ANN001
        return self._inner.create_module(spec)

    def exec_module(self, module) -> None:  # noqa: ANN001
        self._inner.exec_module(module)
        _listen()

    def __getattr__(self, name: str):
        return getattr(self._inner, name)


def announce_compiles() -> None:
    """For a fresh cache directory: one status line at the first kernel compile (numba's
    `numba:compile` event fires only on a cache miss), with an estimate (the last fresh
    compile's total, recorded at exit), so a cold first run does not sit silent."""
    if not fresh or _compile["listening"]:
        return
    _compile["listening"] = True
    if "numba" in sys.modules:
        _listen()
    else:
        sys.meta_path.insert(0, _AfterNumbaImport())


def _prune(root: Path, keep: int) -> None:
    """Remove all but the `keep` most recently used cache versions."""
    dirs = sorted((d for d in root.iterdir() if d.is_dir()), key=lambda d: d.stat().st_mtime)
    for d in dirs[:-keep]:
        shutil.rmtree(d, ignore_errors=True)
