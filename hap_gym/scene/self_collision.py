"""Which of the robot's link pairs to check for self-collision, as MoveIt's setup assistant
chooses them, and the disk cache of that choice.

Excluded: adjacent pairs, pairs joined rigidly (fixed joints only), pairs touching in >= 95 % of
random configurations ("always") and pairs never touching in `samples` random configurations
("never"; seeded, so the same pairs every run). The rest are checked, and give the trajectory
optimiser its self-distance terms. The analysis costs about 0.2 s, so it is kept once per process
and on disk as JSON, keyed by the URDF's bytes, the sample count and PyBullet's API version.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hap_gym.scene.bodies import RobotBody
from hap_gym.scene.client import p
from hap_gym.util.paths import cache_root

Pair = tuple[int, int]

#: random configurations of the analysis
SAMPLES = 2000
#: a pair touching in at least this fraction of them is "always" in contact
ALWAYS = 0.95


@dataclass(frozen=True)
class SelfCollisionPairs:
    """Link index pairs (a < b; -1 is the base link).

    disabled: pairs whose PyBullet collision filter is switched off (excluded minus adjacent:
    PyBullet already skips parent/child pairs). excluded: never a self-collision. checked: the
    pairs checked, in link order."""

    disabled: frozenset[Pair]
    excluded: frozenset[Pair]
    checked: tuple[Pair, ...]


#: per-process memo, keyed by URDF file, its mtime and the sample count
_MEMO: dict[tuple, SelfCollisionPairs] = {}


def forget() -> None:
    """Drop the per-process memo (the next query reads the disk cache, or analyses)."""
    _MEMO.clear()


def self_collision_pairs(
    robot: RobotBody, urdf: Path, lower: np.ndarray, upper: np.ndarray, samples: int = SAMPLES
) -> SelfCollisionPairs:
    """The pairs of the robot loaded from `urdf`: from the memo, the disk cache, or `analyse`."""
    key = (str(urdf), urdf.stat().st_mtime_ns, samples)
    if key not in _MEMO:
        _MEMO[key] = _cached(robot, urdf, lower, upper, samples)
    return _MEMO[key]


def cache_path(urdf: Path, samples: int) -> Path:
    """The JSON file that keeps the analysis of `urdf` at `samples` samples."""
    h = hashlib.sha256(urdf.read_bytes())
    h.update(f"samples={samples};api={p.getAPIVersion()};v=1".encode())
    return cache_root() / "self-collision" / f"{urdf.stem}-{h.hexdigest()[:16]}.json"


def _cached(
    robot: RobotBody, urdf: Path, lower: np.ndarray, upper: np.ndarray, samples: int
) -> SelfCollisionPairs:
    path = cache_path(urdf, samples)
    try:
        raw = json.loads(path.read_text())
        disabled, excluded = (
            frozenset(tuple(pr) for pr in raw[k]) for k in ("disabled", "excluded")
        )
        return SelfCollisionPairs(disabled, excluded, tuple(tuple(pr) for pr in raw["checked"]))
    except (OSError, ValueError, KeyError, TypeError):
        pass  # missing or unreadable: compute it
    pairs = analyse(robot, lower, upper, samples)
    out = {
        "disabled": sorted(pairs.disabled),
        "excluded": sorted(pairs.excluded),
        "checked": list(pairs.checked),
    }
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(out))
        tmp.replace(path)
    except OSError:
        pass  # a read-only cache: recompute next time
    return pairs


def analyse(
    robot: RobotBody, lower: np.ndarray, upper: np.ndarray, samples: int = SAMPLES
) -> SelfCollisionPairs:
    """The analysis itself, on the robot's body (its joints are left at the last sample): contacts
    between its links at `samples` configurations drawn uniformly in [lower, upper] (seed 0)."""
    c = robot.client
    shaped = robot.shaped_links
    pairs = [(a, b) for i, a in enumerate(shaped) for b in shaped[i + 1 :]]
    rigid = {pr for pr in pairs if robot.rigidly_joined(*pr)}
    adjacent = {(min(j, pj), max(j, pj)) for j, pj in robot.parent.items()}
    Q = np.random.default_rng(0).uniform(lower, upper, size=(samples, len(lower)))
    counts = dict.fromkeys(pairs, 0)
    for q in Q:
        robot.set_q(q)
        c.performCollisionDetection()
        seen = set()
        for cp in c.getContactPoints(robot.body, robot.body):
            if cp[8] < 0:
                seen.add((min(cp[3], cp[4]), max(cp[3], cp[4])))
        for pair in seen & counts.keys():
            counts[pair] += 1
    always = {pr for pr, n in counts.items() if n >= ALWAYS * samples}
    never = {pr for pr, n in counts.items() if n == 0}
    disabled = (always | never | rigid) - adjacent
    excluded = disabled | adjacent
    return SelfCollisionPairs(
        frozenset(disabled), frozenset(excluded), tuple(pr for pr in pairs if pr not in excluded)
    )
