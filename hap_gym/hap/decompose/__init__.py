"""ε-Gromov-Hausdorff task-space decomposition, HAP's offline stage (paper Alg. 1–4, Sec. IV-D).

This package is PyBullet-free. It works on arrays and one callback:

* the task graph: node positions (N, 3) and undirected edges (E, 2) that the caller already knows
  to be feasible (IK along the interpolated edge), see :func:`radius_edges`;
* the IK solutions of every node as CSR (:class:`IKSet`: ``solutions`` (S, dof), ``offsets``
  (N + 1,), optional ``twin_group`` (S,)), or a list of them, one per base pose (mobile variant);
* ``segments_free(qa (B, dof), qb (B, dof)) -> bool (B,)``: whether the straight configuration-space
  segments qa→qb are collision-free (checked at ``params.cspace_resolution``; see
  :func:`interpolated_segment_checker` to build one from a per-configuration checker);
* the parameters: :class:`hap_gym.config.hap.HAPSpec`, the env's own validated model.

:func:`decompose` returns a :class:`hap_gym.hap.decomposition.Decomposition`.

Modules, by job: ``params`` (how the core reads the parameters, their JSON, the cache key),
``graph`` (radius edges, d_T, the CSR task graph), ``ik`` (the IK sets as internal tables),
``twins`` (2π twin groups: segment classes and twin tables), ``hashset`` and ``kernels`` (numba
hash sets; the Alg. 2 Dijkstra kernel and the bundles it takes), ``lazy`` (lazy collision checking
of all runs of an iteration) and ``alg1`` (Alg. 1 and assembling the result).

Readings chosen where the paper / hap.md are loose (all documented again where they are used):

* An edge t→u is admissible iff ``|d_C(θ(t), p) − d_T(t, u)| < ε`` and its segment is free. Alg. 3
  only states ``d_C < ε + d_T``; the other side ``d_T − d_C < ε`` is *not* implied when an edge can
  be longer than ε in task space (``edge_radius > ε``), e.g. two distant poses reached by nearly the
  same configuration. hap.md requires both sides on every edge, so both are tested.
* Edge cost ``l(t→u) = d_C(θ(t), θ(u)) + ρ·ω(u) + [i ≥ 1]·ρ_s·‖θ(u) − q_avg⁰‖₂``: the penalties
  are charged on the node being entered. Alg. 3 picks the admissible solution of an unmapped node
  minimising this full cost (the bias term is what "biases the chosen IK solutions" towards q_avg⁰);
  ω(u) is the same for all solutions of u, so without ρ_s it is exactly the paper's min-d_C rule.
  Ties go to the lowest solution index.
* ``‖·‖₂`` is used for the subspace bias, the root threshold ζ and the home configuration (the
  public reference implementation does the same).
* E^i holds every edge whose relaxation improved its child (Alg. 4), not only the final
  shortest-path tree; each is stored parent→child. Stored edge costs are pure d_C.
* J sums the final path cost of every node except the root, unreached nodes counting c_max.
* Roots are sampled without replacement from the open nodes that have at least one root-admissible
  solution (within ζ of q_avg⁰ for i ≥ 1); "no admissible root" therefore means no such node.
* Coverage is the share of valid nodes (≥ 1 IK solution under some base pose) mapped by at least
  one kept subspace.

Lazy collision checking (why it is exact) is explained in :func:`generate_map`.

Speed: all Alg. 2 runs of an iteration (every admissible solution of every sampled root, of every
candidate base pose) run in parallel in one numba kernel over CSR adjacency and CSR IK solutions
with a binary heap (``kernels``); segment verdicts live in numba hash sets keyed by segment class
(twins shifted by a common 2π vector share one), shared by all runs, roots and subspaces, and runs
go in stages with an early stop (``lazy``). Use ``numba.set_num_threads`` to limit the threads.
For a mobile base with one callable ``segments_free`` the same checker is used for every base
pose; pass one callable per base pose when collisions depend on the base.
"""

from hap_gym.hap.decompose.alg1 import (
    MapResult,
    ProgressInfo,
    decompose,
    generate_map,
    home_config,
)
from hap_gym.hap.decompose.graph import radius_edges, task_distances
from hap_gym.hap.decompose.ik import IKSet
from hap_gym.hap.decompose.lazy import SegmentsFree, interpolated_segment_checker
from hap_gym.hap.decompose.params import cache_key, params_json

__all__ = [
    "IKSet",
    "MapResult",
    "ProgressInfo",
    "SegmentsFree",
    "cache_key",
    "decompose",
    "generate_map",
    "home_config",
    "interpolated_segment_checker",
    "params_json",
    "radius_edges",
    "task_distances",
]
