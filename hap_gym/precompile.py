"""Compile every numba kernel once, in parallel processes, before a job needs them.

A fresh kernel cache (a new checkout, an edited kernel module: `hap_gym.util.numba_cache`)
costs about 140 s of compiling on this project's kernels, and numba compiles in one thread.
Left to the job, each process that needs a kernel compiles it: two pytest-xdist workers and
the CLI subprocesses of a test compiled the same kernels at once, and the first env of a cold
test run took 140 s. `precompile()` splits the kernels into groups of about the same compile
time and compiles them in parallel processes (one per core), so the job then loads them
from the cache.

Kernels call kernels (RRT-Connect and the decomposition call the geometry), and numba compiles a
callee inside its caller unless the callee's cache is written: so the groups run in two stages,
each of two processes, and a stage's groups share no callee that the stage before did not compile:

1. ``geometry``: the compiled geometry (validity and distances) and the UR IK, as a `World`
   builds them; ``timing``: TOPP-RA, the paper's measure and the numeric IK (the Sawyer's);
2. ``planner``: RRT-Connect, its repair, edges and paths, and full-mode moves from home to
   shelf poses (the optimiser's rows); ``offline``: RRT-Connect's shortcuts, and decompositions
   of parts of the UR5's and the Sawyer's task spaces (the offline kernels).

`python -m hap_gym.precompile` runs `precompile()`; `python -m hap_gym.precompile GROUP ...`
compiles the named groups in this process (what each process of `precompile` runs).
`tests/test_precompile.py` checks that envs built and stepped after the groups add no kernel
signature.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np


def _geometry_group() -> None:
    from hap_gym.config.spec import load_env_spec
    from hap_gym.scene.world import World

    World(load_env_spec("bookshelf-ur5")).close()  # UR IK, distance rows, validity


def _timing_group() -> None:
    from hap_gym.config.spec import load_env_spec
    from hap_gym.kinematics.robot import Robot, pose_from_xyz_rpy
    from hap_gym.motion.measure import paper_measure
    from hap_gym.motion.pipeline import resolve_limits
    from hap_gym.motion.topp import retime_topp

    spec = load_env_spec("bookshelf-ur5")
    robot = Robot.from_spec(spec)
    lim = resolve_limits(robot, spec.motion)  # read-only arrays, as a planner's (one signature)
    path = np.linspace(np.zeros(robot.dof), np.full(robot.dof, 0.1), 3)
    retime_topp(path, lim.vmax, lim.amax, spec.motion.sample_rate, spec.motion.toppra_gridpoints)
    paper_measure(path, lim.vmax, 4)
    sawyer = load_env_spec("bookshelf-sawyer")
    H = pose_from_xyz_rpy(sawyer.home.position, sawyer.home.rpy)
    Robot.from_spec(sawyer).ik_batch(H[None])  # the numeric IK kernel


def _planner_group() -> None:
    from hap_gym.config.spec import load_env_spec
    from hap_gym.motion.model import compiled, planning_model
    from hap_gym.motion.pipeline import SegmentPlanner
    from hap_gym.motion.rrt import warm_up as rrt_warm_up
    from hap_gym.scene.reach import valid_ik
    from hap_gym.scene.taskspace import grid_poses
    from hap_gym.scene.world import World

    spec = load_env_spec("bookshelf-ur5")
    with World(spec) as world:
        planner = SegmentPlanner(world, spec.motion, "full")
        kernel = compiled(planning_model(planner.model))
        if kernel is not None:
            rrt_warm_up(kernel, shortcuts=False)  # the offline group's
        planner.warm_up()
        # moves from home to shelf poses: the optimiser meets the shelf (its hinge rows)
        q0 = world.home_solutions[0]
        goals = valid_ik(world, grid_poses(spec)[::40]).configs
        for q1 in goals[:: max(1, len(goals) // 6)]:
            planner.plan(q0, q1)


def _offline_group() -> None:
    from hap_gym.config.spec import load_env_spec
    from hap_gym.hap.offline import run_decomposition
    from hap_gym.motion.model import compiled, planning_model
    from hap_gym.motion.rrt import warm_up_shortcuts
    from hap_gym.scene.taskspace import grid_poses
    from hap_gym.scene.world import World

    with World(load_env_spec("bookshelf-ur5")) as world:  # its geometry: the stage before's
        kernel = compiled(planning_model(world))
        if kernel is not None:
            warm_up_shortcuts(kernel)  # the planner group's other half

    # parts of two task spaces, each with more than one subspace (the lazy checks' kernels)
    for name, part in (("bookshelf-ur5", slice(None, None, 5)), ("bookshelf-sawyer", slice(10))):
        spec = load_env_spec(name)
        poses = grid_poses(spec)[part]
        run_decomposition(spec, poses=poses, use_cache=False, progress=lambda _: None)


GROUPS: dict[str, Callable[[], None]] = {
    "geometry": _geometry_group,
    "timing": _timing_group,
    "planner": _planner_group,
    "offline": _offline_group,
}
#: the order `precompile` runs the groups in: a stage's groups in parallel, then the next stage
STAGES: tuple[tuple[str, ...], ...] = (("geometry", "timing"), ("planner", "offline"))


def compile_groups(names: list[str]) -> None:
    """Compile the kernels of the named groups in this process, in order."""
    unknown = [n for n in names if n not in GROUPS]
    if unknown:
        raise ValueError(f"unknown kernel group(s) {unknown}; known: {sorted(GROUPS)}")
    for n in names:
        GROUPS[n]()


def precompile(jobs: int | None = None, stages: tuple[tuple[str, ...], ...] = STAGES) -> float:
    """Compile every group, stage by stage, with up to `jobs` processes at once (default: the
    CPUs); returns the wall time. Raises RuntimeError with a group's stderr if one fails."""
    jobs = max(1, jobs or os.cpu_count() or 1)
    t0 = time.perf_counter()
    for stage in stages:
        batches = [list(stage[i::jobs]) for i in range(min(jobs, len(stage)))]
        procs = [
            (
                b,
                subprocess.Popen(
                    [sys.executable, "-m", "hap_gym.precompile", *b],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.PIPE,
                    text=True,
                ),
            )  # fmt: skip
            for b in batches
        ]
        failed = []
        for b, p in procs:
            _, err = p.communicate()
            if p.returncode != 0:
                failed.append(f"kernel group(s) {b} exited {p.returncode}: {err.strip()[-2000:]}")
        if failed:
            raise RuntimeError("; ".join(failed))
    return time.perf_counter() - t0


def precompile_if_fresh() -> None:
    """A job's first run on a fresh kernel cache (this source, this cache folder) compiles the
    kernels on every core first (about 70 s on 2 cores, against 140 s in one process); a warm
    cache, or one core, skips it. A failed compile is reported and the job compiles what it
    needs itself."""
    from hap_gym.util import numba_cache
    from hap_gym.util.status import status

    jobs = os.cpu_count() or 1
    if not numba_cache.fresh or jobs < 2:
        return
    status("compiling the numba kernels, two processes at once (once for this source)")
    try:
        status(f"compiled in {precompile(jobs):.0f} s")
    except RuntimeError as e:
        status(f"the parallel compile failed ({e}); compiling as the job goes")


if __name__ == "__main__":
    if sys.argv[1:]:
        compile_groups(sys.argv[1:])
    else:
        print(f"hap-gym: compiled the numba kernels in {precompile():.0f} s", file=sys.stderr)
