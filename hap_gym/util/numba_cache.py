"""Where numba keeps hap-gym's compiled kernels: one directory per version of their source.

numba's `cache=True` checks each function's own source file, not the modules whose kernels it
calls: a kernel in `motion/rrt.py` kept running the old `geometry.py` helpers it was compiled
with after those changed (a benchmark once timed that stale code). So the cache directory is
keyed by a hash of every package module that defines compiled kernels: editing any of them
starts a fresh cache (one recompilation, about 30-40 s), and nothing stale can be loaded.

The directory is `$HAP_GYM_CACHE/numba/<hash>` (default `~/.cache/hap-gym`); the newest few are
kept. A `NUMBA_CACHE_DIR` set by the user wins.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
from pathlib import Path

from hap_gym.util.paths import cache_root

_PKG = Path(__file__).resolve().parent.parent  # the hap_gym package
KEEP = 3  # cache versions kept (a branch switch back and forth should not recompile)
active: Path | None = None  # the directory `configure` chose (None: not configured, or the user's)


def kernel_sources() -> list[Path]:
    """The package's modules that define numba kernels."""
    return sorted(p for p in _PKG.rglob("*.py") if "@njit" in p.read_text(encoding="utf-8"))


def source_hash() -> str:
    h = hashlib.sha256()
    for p in kernel_sources():
        h.update(p.relative_to(_PKG).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def configure() -> Path | None:
    """Point numba at the cache directory of the current kernel sources (before any kernel
    module is imported); returns it, or None when the user set `NUMBA_CACHE_DIR`."""
    global active
    if os.environ.get("NUMBA_CACHE_DIR") and os.environ["NUMBA_CACHE_DIR"] != str(active):
        active = None
        return None
    root = cache_root() / "numba"
    path = root / source_hash()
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
    return path


def _prune(root: Path, keep: int) -> None:
    """Remove all but the `keep` most recently used cache versions."""
    dirs = sorted((d for d in root.iterdir() if d.is_dir()), key=lambda d: d.stat().st_mtime)
    for d in dirs[:-keep]:
        shutil.rmtree(d, ignore_errors=True)
