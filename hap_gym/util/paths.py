"""Resolve the project's data folders (envs/, agents/, assets/) in one place.

From a source checkout they are the top-level folders next to `hap_gym/`; in an installed wheel they
are shipped inside the package as `hap_gym/_data/`.
"""

from __future__ import annotations

import os
from pathlib import Path

_PKG = Path(__file__).resolve().parent.parent  # the hap_gym package


def data_root() -> Path:
    """Folder that holds `envs/`, `agents/` and `assets/`."""
    shipped = _PKG / "_data"
    if (shipped / "envs").is_dir():
        return shipped
    return _PKG.parent


def envs_dir() -> Path:
    return data_root() / "envs"


def agents_dir() -> Path:
    return data_root() / "agents"


def assets_dir() -> Path:
    return data_root() / "assets"


def cache_root() -> Path:
    """Where hap-gym keeps what it computes once (decompositions, numba kernels, self-collision
    pairs): `$HAP_GYM_CACHE`, default `~/.cache/hap-gym`."""
    return Path(os.environ.get("HAP_GYM_CACHE", Path.home() / ".cache" / "hap-gym"))
