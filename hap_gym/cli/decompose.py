"""`hap-gym decompose ENV`: HAP's offline stage (the ε-GHA task-space decomposition)."""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path
from typing import Any

from hap_gym.cli.inputs import (
    UsageError,
    decomposition_bar,
    load_user_poses,
    output_path,
    parse_overrides,
    resolve_env,
)
from hap_gym.cli.output import emit
from hap_gym.cli.parser import env_arg

PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from hap_gym.hap.offline import run_decomposition

    spec, params, poses = args.spec, args.params, args.user_poses
    with decomposition_bar(params.max_subspaces) as bar:
        dec, info = run_decomposition(
            spec,
            params=params,
            poses=poses,
            empty_scene=args.empty_scene,
            use_cache=not args.no_cache,
            progress=bar,
        )
    valid = dec.valid
    if poses is not None:
        n, n_valid = len(valid), int(valid.sum())
        scene = "with no shelf (--empty-scene)" if args.empty_scene else "in the scene"
        if n_valid == 0:
            raise UsageError(
                "--poses",
                f"none of the {n} poses in {args.poses} has a collision-free IK solution {scene}"
                " at any base pose: nothing to decompose",
            )
        if n_valid < n:
            warnings.warn(
                f"--poses: {n - n_valid} of the {n} poses have no collision-free IK solution "
                f"{scene}; the decomposition covers the other {n_valid}",
                stacklevel=1,
            )
    if args.out:
        dec.save_npz(args.out)
    if args.plot:
        from hap_gym.viz.plot import plot_decomposition

        plot_decomposition(spec, dec, args.plot)
    covered = np.zeros(len(valid), dtype=bool)
    for k in range(dec.n_subspaces):
        covered[dec.mapped(k)] = True
    reach = dec.subspace_reachable.tolist()
    result = {
        "env": spec.name,
        "n_poses": int(len(valid)),
        "n_valid": int(valid.sum()),
        "n_edges": info.get("n_edges"),
        "subspaces": [
            {
                "size": int(len(dec.mapped(k))),
                "base_index": int(dec.base_index[k]),
                "reachable_from_home": reach[k] if reach is not None else None,
            }
            for k in range(dec.n_subspaces)
        ],
        "coverage": float(covered[valid].mean()) if valid.any() else 0.0,
        "gha_violations": int(dec.gha_violations()),
        "seconds": float(info["seconds"]),
        "cache": info["cache"],
        "stop_reason": dec.stats.get("stop_reason"),
        "params": params.model_dump(),
    }
    emit(result, args.json)
    return 0


def check(args: argparse.Namespace) -> None:
    args.spec = resolve_env(args.env)
    overrides = parse_overrides(args.set)
    try:
        args.user_poses = load_user_poses(args.poses) if args.poses else None
    except ValueError as e:
        raise UsageError("--poses", str(e)) from None
    if args.out:
        output_path(args.out, "--out", (".npz",))
    if args.plot:
        output_path(args.plot, "--plot", PLOT_SUFFIXES)
    from hap_gym.hap.offline import load_hap_params  # imports PyBullet: after the cheap checks

    try:
        args.params = load_hap_params(args.spec, overrides)
    except ValueError as e:
        raise UsageError("--set", str(e)) from None


def add_parser(sub: Any) -> None:
    dc = sub.add_parser("decompose", help="HAP offline stage: ε-GHA task-space decomposition")
    env_arg(dc)
    dc.add_argument(
        "--poses",
        help="user poses instead of the env's grid: an .npy of (N, 4, 4) tool-tip poses in the "
        "world frame, or an .npz holding them as 'poses' (or FILE.npz:NAME)",
    )
    dc.add_argument(
        "--empty-scene", action="store_true", help="no shelf: robot self-collision only"
    )
    dc.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a parameter of the env's hap: section (repeatable)",
    )
    dc.add_argument("--out", type=Path, help="also write the result to this .npz")
    dc.add_argument(
        "--plot", type=Path, help="draw the poses coloured by subspace (.png/.pdf/.svg)"
    )
    dc.add_argument("--no-cache", action="store_true", help="recompute (and do not store)")
    dc.add_argument("--json", action="store_true", help="print the result as JSON")
    dc.set_defaults(func=run, check=check)
