"""Resolve the project's data folders (envs/, agents/, hyperparams/, assets/) in one place.

From a source checkout they are the top-level folders next to `hap_gym/`; in an installed wheel they
are shipped inside the package as `hap_gym/_data/`.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from pathlib import Path

from hap_gym.util import float_pin

_PKG = Path(__file__).resolve().parent.parent  # the hap_gym package


def data_root() -> Path:
    """Folder that holds `envs/`, `agents/`, `hyperparams/` and `assets/`."""
    shipped = _PKG / "_data"
    if (shipped / "envs").is_dir():
        return shipped
    return _PKG.parent


def envs_dir() -> Path:
    return data_root() / "envs"


def agents_dir() -> Path:
    return data_root() / "agents"


def hyperparams_dir() -> Path:
    """The shipped training settings (`hap-gym train --config`), one file per shipped policy."""
    return data_root() / "hyperparams"


def assets_dir() -> Path:
    return data_root() / "assets"


class CacheRootError(RuntimeError):
    """Neither `$HAP_GYM_CACHE` nor the fallback folder can hold the cache."""


_CACHE_ROOTS: dict[str, Path] = {}  # wanted root -> the usable root chosen for it


def _unusable(folder: Path) -> str | None:
    """Why `folder` cannot hold the cache (it is created if missing), or None."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        return "it exists and is not a folder"
    except NotADirectoryError:
        return "a part of the path is a regular file, not a folder"
    except OSError as e:
        return e.strerror or str(e)
    if not os.access(folder, os.W_OK | os.X_OK):
        return "it is not writable"
    return None


def fallback_cache_root() -> Path:
    """The cache used when `$HAP_GYM_CACHE` is unusable: a per-user folder in the temp dir."""
    uid = os.getuid() if hasattr(os, "getuid") else os.environ.get("USERNAME", "user")
    return Path(tempfile.gettempdir()) / f"hap-gym-cache-{uid}"


def cache_root() -> Path:
    """Where hap-gym keeps what it computes once (decompositions, numba kernels, self-collision
    pairs): `$HAP_GYM_CACHE`, default `~/.cache/hap-gym`, created if missing (its `portable/`
    folder in a process under the portable float pin, `util.float_pin`). If it cannot be
    used (e.g. a part of the path is a file, or it is read-only), the cache moves to
    `fallback_cache_root()` with a warning; `CacheRootError` if that fails too."""
    wanted = Path(os.environ.get("HAP_GYM_CACHE") or Path.home() / ".cache" / "hap-gym")
    wanted = wanted.expanduser()
    key = str(wanted)
    if key in _CACHE_ROOTS:
        return _CACHE_ROOTS[key]
    problem = _unusable(wanted)
    root = wanted
    if problem is not None:
        root = fallback_cache_root()
        again = _unusable(root)
        if again is not None:
            raise CacheRootError(
                f"cache folder {wanted} is unusable ({problem}), and so is the fallback {root} "
                f"({again}); set HAP_GYM_CACHE to a writable folder"
            )
        warnings.warn(
            f"cache folder {wanted} is unusable ({problem}); using {root} instead "
            "(set HAP_GYM_CACHE to a writable folder)",
            stacklevel=2,
        )
    if float_pin.is_pinned(os.environ):
        # a run under the portable float pin computes its own decompositions and kernels: a
        # host-path process's (IK configs 1 ulp apart, kernels for this CPU) would leak into it
        root = root / "portable"
        root.mkdir(parents=True, exist_ok=True)
    _CACHE_ROOTS[key] = root
    return root
