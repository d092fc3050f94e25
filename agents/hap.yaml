# HAP (Sukkar et al.): offline decomposition parameters per robot, then online sequencing settings.
# Paper values (Sec. VI, shared/reference/hap.md); edge_radius and cspace_resolution follow the
# public reference implementation. Override any key on the CLI: `hap-gym decompose ENV --set epsilon=0.4`.
kind: hap
seeds: roadmap            # roadmap paths seed the trajectory optimiser (hap-noprior: straight)
decomposition:
  ur5:
    epsilon: 0.35
    edge_radius: 0.09
    num_roots: 10
    max_subspaces: 5
    min_subspace_size: 10
    coverage_target: 1.0
    c_max: 5.0
    rho: 2.0
    rho_s: 0.02
    zeta: 6.0
    cspace_resolution: 0.05
    metric_c: linf
    metric_t: l2
    seed: 0
  sawyer:
    epsilon: 0.85
    edge_radius: 0.09
    num_roots: 10
    max_subspaces: 1
    min_subspace_size: 10
    coverage_target: 1.0
    c_max: 5.0
    rho: 2.0
    rho_s: 0.02
    zeta: 6.0
    cspace_resolution: 0.05
    metric_c: linf
    metric_t: l2
    seed: 0
online:
  k_nearest: 10
  match_threshold: 0.7    # L2 in C-space
  tsp_time_limit_s: 0.01  # OR-Tools guided local search budget for groups of more than 12
  drop_smallest_subspaces: 0  # the paper dropped the UR5's two smallest; here they hold 33 and 18
                              # poses of real shelf regions, and dropping them left those tasks to
                              # the fallback (5 failed segments instead of 3 on the compare seeds)
