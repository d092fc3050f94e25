"""The baseline sequencers (RoboTSP, Cluster-RTSP), greedy and random behind the `Sequencer`
interface. They act at the home base only: they have no notion of a mobile base."""

from __future__ import annotations

import time

import numpy as np

from hap_gym.sequencing.cluster_rtsp import cluster_rtsp_sequence, default_cluster_weights
from hap_gym.sequencing.greedy import greedy_sequence
from hap_gym.sequencing.problem import Plan, Problem, Step, finish_plan, home_step
from hap_gym.sequencing.robotsp import robotsp_sequence


def _ordered_steps(problem: Problem, order, configs) -> list[Step]:
    b = problem.home_base
    steps = [
        Step(int(t), np.asarray(q, float).copy(), b) for t, q in zip(order, configs, strict=True)
    ]
    steps.append(home_step(problem, b))
    return steps


def _home_base_plan(method: str, problem: Problem, res, t0: float, info=None) -> Plan:
    """The plan of a baseline result (`order`, `configs`, `unreachable`): tasks in order at the
    home base, straight seeds, then home."""
    steps = _ordered_steps(problem, res.order, res.configs)
    return finish_plan(method, problem, steps, res.unreachable, t0, info=info or {})


def _home_base_unreachable(problem: Problem) -> list[int]:
    return [t for t in range(problem.n_tasks) if len(problem.candidates[problem.home_base][t]) == 0]


class RoboTSPSequencer:
    name = "robotsp"

    def plan(self, problem: Problem) -> Plan:
        t0 = time.perf_counter()
        ik = problem.candidates[problem.home_base]
        res = robotsp_sequence(
            problem.poses[:, :3, 3], ik, problem.q_home, problem.vmax, problem.home_position
        )
        info = {"task_space_cost": res.task_space_cost, "cspace_cost": res.cspace_cost}
        return _home_base_plan(self.name, problem, res, t0, info)


class ClusterRTSPSequencer:
    name = "cluster-rtsp"

    def __init__(self, seed: int = 0, kmax_cluster: int | None = None) -> None:
        self.seed, self.kmax_cluster = seed, kmax_cluster

    def plan(self, problem: Problem) -> Plan:
        t0 = time.perf_counter()
        ik = problem.candidates[problem.home_base]
        dof = len(problem.q_home)
        # the paper sets the cluster maximum to the number of tasks
        kmax = self.kmax_cluster or max(3, problem.n_tasks)
        res = cluster_rtsp_sequence(
            ik, problem.q_home, default_cluster_weights(dof), kmax_cluster=kmax, seed=self.seed
        )
        info = {"n_clusters": res.n_clusters, "cspace_cost": res.cspace_cost}
        return _home_base_plan(self.name, problem, res, t0, info)


class GreedySequencer:
    name = "greedy"

    def plan(self, problem: Problem) -> Plan:
        t0 = time.perf_counter()
        ik = problem.candidates[problem.home_base]
        res = greedy_sequence(ik, problem.q_start, problem.q_home)
        return _home_base_plan(self.name, problem, res, t0)


class RandomSequencer:
    """Uniformly random order and candidate: a floor for the comparison."""

    name = "random"

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def plan(self, problem: Problem) -> Plan:
        t0 = time.perf_counter()
        ik = problem.candidates[problem.home_base]
        reach = [t for t in range(problem.n_tasks) if len(ik[t])]
        order = [reach[i] for i in self.rng.permutation(len(reach))]
        configs = [ik[t][int(self.rng.integers(len(ik[t])))] for t in order]
        steps = _ordered_steps(problem, order, configs)
        return finish_plan(self.name, problem, steps, _home_base_unreachable(problem), t0)
