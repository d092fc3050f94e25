# HAP-no-prior: the same plan as HAP (same decomposition, matching and TSPs) with straight-line seeds.
kind: hap
seeds: straight
decomposition_from: hap    # the offline parameters are agents/hap.yaml's
online:
  k_nearest: 10
  match_threshold: 0.7
  tsp_time_limit_s: 0.01
  drop_smallest_subspaces: 2
