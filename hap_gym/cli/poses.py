"""`hap-gym poses ENV --out FILE.npy`: a lattice of tool poses over the shelf (for --poses)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from hap_gym.cli.inputs import UsageError, float_above, output_path, resolve_env
from hap_gym.cli.parser import env_arg


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from hap_gym.scene.taskspace import lattice_poses

    poses = lattice_poses(args.spec, args.spacing, args.margin)
    if len(poses) == 0:
        raise UsageError("--spacing", f"no lattice point fits the shelf with {args.spacing} m")
    np.save(args.out, poses, allow_pickle=False)
    print(f"{len(poses)} poses -> {args.out}", file=sys.stderr)
    return 0


def check(args: argparse.Namespace) -> None:
    args.spec = resolve_env(args.env)
    output_path(args.out, "--out", (".npy",))


def add_parser(sub: Any) -> None:
    ps = sub.add_parser(
        "poses", help="write a lattice of tool poses over the shelf (an .npy for --poses)"
    )
    env_arg(ps)
    ps.add_argument("--spacing", type=float_above(0), default=0.05, help="lattice step, m")
    ps.add_argument(
        "--margin", type=float_above(0, True), default=0.05, help="inset from the outer faces, m"
    )
    ps.add_argument("--out", type=Path, required=True, help="the .npy to write")
    ps.set_defaults(func=run, check=check)
