# HAP-no-prior: the same plan as HAP (same decomposition, matching and TSPs) with straight-line seeds.
kind: hap
seed_paths: straight
online:
  k_nearest: 10
  match_threshold: 0.7
  tsp_time_limit_s: 0.01
  drop_smallest_subspaces: 0  # the paper dropped the UR5's two smallest; here they hold 33 and 18
                              # poses of real shelf regions, and dropping them left those tasks to
                              # the fallback (5 failed segments instead of 3 on the compare seeds)
