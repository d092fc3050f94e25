"""`hap_gym.precompile`: its groups compile every kernel signature a job then uses.

Checked by signatures, not by timing: in a fresh process the groups run first (loading from the
kernel cache or compiling), then envs of the three robots are built and stepped in both motion
modes and parts of two task spaces are decomposed; every (kernel, signature) pair the job adds is
a kernel the groups missed, which a cold run would compile inside the job."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from hap_gym.precompile import compile_groups, precompile

SCRIPT = r"""
import json, sys
import numpy as np
import gymnasium as gym
import hap_gym
from numba.core.registry import CPUDispatcher
from hap_gym.precompile import compile_groups

def signatures():
    out = set()
    for name, mod in list(sys.modules.items()):
        if not name.startswith("hap_gym") or mod is None:
            continue
        for attr, obj in list(vars(mod).items()):
            if isinstance(obj, CPUDispatcher):
                out |= {(f"{obj.py_func.__module__}:{obj.py_func.__qualname__}", str(s))
                        for s in obj.signatures}
    return out

compile_groups(["geometry", "timing", "planner", "offline"])
import hap_gym.agents, hap_gym.hap.offline, hap_gym.scene.taskspace  # the job's modules
before = signatures()
from hap_gym.agents import make as make_agent
for env_id, motion in [("hap_gym/Bookshelf-UR5-v0", "full"), ("hap_gym/Bookshelf-UR5-v0", "fast"),
                       ("hap_gym/Bookshelf-Sawyer-v0", "fast"),
                       ("hap_gym/Bookshelf-UR5Mobile-v0", "full")]:
    env = gym.make(env_id, num_tasks=4, motion=motion)
    for name in ("hap", "greedy"):
        agent = make_agent(name, env)
        obs, info = env.reset(seed=3)
        agent.reset(obs, info)
        done = False
        while not done:
            obs, r, term, trunc, info = env.step(agent.act(obs, info))
            done = term or trunc
    env.close()
from hap_gym.config.spec import load_env_spec
for name, sl in [("bookshelf-ur5", slice(1, None, 4)), ("bookshelf-sawyer", slice(10, 40))]:
    spec = load_env_spec(name)
    hap_gym.hap.offline.run_decomposition(
        spec, poses=hap_gym.scene.taskspace.grid_poses(spec)[sl], use_cache=False,
        progress=lambda _: None)
print(json.dumps(sorted(signatures() - before)))
"""


def test_a_job_after_the_groups_compiles_no_new_kernel_signature():
    r = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=600
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    new = json.loads(r.stdout.strip().splitlines()[-1])
    assert new == [], f"kernels the precompile groups miss (compiled inside the job): {new}"


def test_an_unknown_group_is_named():
    with pytest.raises(ValueError, match="unknown kernel group.*'plan'.*known"):
        compile_groups(["plan"])


def test_a_failing_group_process_is_an_error_naming_it_with_its_stderr():
    with pytest.raises(RuntimeError, match=r"(?s)group\(s\) \['nope'\] exited 1: .*unknown kernel"):
        precompile(stages=(("nope",),))
