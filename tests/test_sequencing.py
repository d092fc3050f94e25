"""Online sequencing on the real bookshelf: every method's plan is a valid tour through home."""

from __future__ import annotations

import numpy as np
import pytest

from hap_gym.agents.planners import make_sequencer
from hap_gym.config.spec import load_env_spec
from hap_gym.hap.offline import run_decomposition
from hap_gym.scene.taskspace import sample_objects, sample_tasks, task_candidates
from hap_gym.scene.world import World
from hap_gym.sequencing.problem import HOME, Problem

METHODS = ["hap", "hap-noprior", "robotsp", "cluster-rtsp", "greedy", "random"]


@pytest.fixture(scope="module")
def setup():
    spec = load_env_spec("bookshelf-ur5")
    dec, _ = run_decomposition(spec)
    world = World(spec)
    rng = np.random.default_rng(7)
    world.set_objects(sample_objects(spec, rng))
    poses = sample_tasks(spec, 12, rng)
    poses[3, :3, 3] = (2.0, 0.0, 0.5)  # far out of reach: must be reported
    cands, ik_time, _ = task_candidates(world, poses)
    home_pos = world.robot.fk(dec.home)[:3, 3]
    prob = Problem(poses, cands, dec.home, dec.home, 0, 0, ik_time, world.robot.vmax, home_pos)
    yield spec, dec, world, prob
    world.close()


@pytest.mark.parametrize("method", METHODS)
def test_each_reachable_task_once_and_back_home(setup, method):
    _, dec, _, prob = setup
    plan = make_sequencer(method, dec).plan(prob)
    reachable = [t for t in range(prob.n_tasks) if prob.reachable(t)]
    assert 3 in plan.unreachable and 3 not in reachable
    assert sorted(plan.task_order()) == reachable
    assert plan.steps[-1].task == HOME
    assert np.allclose(plan.steps[-1].goal, prob.q_home)
    for s in plan.steps:
        if s.task != HOME:
            cands = prob.candidates[s.base_index][s.task]
            assert np.abs(cands - s.goal).max(axis=1).min() < 1e-12, "goal is a candidate"
    assert plan.sequencing_time_s >= plan.ik_time_s == prob.ik_time_s


def test_hap_switches_subspace_only_through_home(setup):
    _, dec, _, prob = setup
    plan = make_sequencer("hap", dec).plan(prob)
    last_sub = None
    for s in plan.steps:
        if s.task == HOME:
            last_sub = None
            continue
        if last_sub is not None and s.subspace >= 0:
            assert s.subspace == last_sub, "a subspace change without a trip home"
        last_sub = s.subspace


def test_hap_seeds_use_edges_of_one_subspace(setup):
    _, dec, _, prob = setup
    plan = make_sequencer("hap", dec).plan(prob)
    seeded = [s for s in plan.steps if s.seed is not None]
    assert seeded, "HAP gives roadmap seeds between tasks of a subspace"
    for s in seeded:
        k = s.subspace
        E = {tuple(sorted(e)) for e in dec.subspace_edges(k).tolist()}
        mapped = dec.configs[k]
        inner = s.seed[1:-1]
        nodes = [int(np.flatnonzero(np.all(np.abs(mapped - q) < 1e-12, axis=1))[0]) for q in inner]
        for a, b in zip(nodes[:-1], nodes[1:], strict=True):
            assert (min(a, b), max(a, b)) in E
    noprior = make_sequencer("hap-noprior", dec).plan(prob)
    assert noprior.task_order() == plan.task_order()
    assert all(s.seed is None for s in noprior.steps)


@pytest.mark.parametrize("method", ["hap", "cluster-rtsp", "random"])
def test_plans_are_deterministic(setup, method):
    _, dec, _, prob = setup
    a = make_sequencer(method, dec).plan(prob)
    b = make_sequencer(method, dec).plan(prob)
    assert a.task_order() == b.task_order()
    for sa, sb in zip(a.steps, b.steps, strict=True):
        assert np.array_equal(sa.goal, sb.goal)


def test_hap_replans_from_mid_tour_within_its_subspace_then_home(setup):
    """A replan away from home (the expert's view mid-episode) finishes the robot's own
    subspace from where it is, and changes subspace only through home; with nothing left in
    its subspace, its first step is home."""
    from dataclasses import replace

    _, dec, _, prob = setup
    seq = make_sequencer("hap", dec)
    full = seq.plan(prob)
    groups = {s.subspace for s in full.steps if s.task != HOME and s.subspace >= 0}
    assert len(groups) >= 2, "the fixture needs tasks in two subspaces"
    first = full.steps[0]
    # the robot has done the first task of the first subspace: the rest of it comes first
    done = [first.task]
    keep = [t for t in range(prob.n_tasks) if t not in done]
    mid = replace(
        prob,
        poses=prob.poses[keep],
        candidates=[[c[t] for t in keep] for c in prob.candidates],
        q_start=first.goal.copy(),
    )
    assert seq.subspaces.locate(mid.q_start, mid.base_start)[0] == first.subspace
    plan = seq.plan(mid)
    order = [s.subspace for s in plan.steps]
    home_at = next(i for i, s in enumerate(plan.steps) if s.task == HOME)
    assert home_at > 0 and set(order[:home_at]) == {first.subspace}
    same = [t for t in keep if full.info["matched"][t] == first.subspace]
    assert sorted(keep[s.task] for s in plan.steps[:home_at]) == sorted(same)
    assert np.allclose(plan.steps[0].seed[0], first.goal), "the seed starts where the robot is"
    # nothing left of its subspace: home first
    others = [t for t in keep if t not in same]
    away = replace(
        mid,
        poses=prob.poses[others],
        candidates=[[c[t] for t in others] for c in prob.candidates],
    )
    assert seq.plan(away).steps[0].task == HOME
