# HAP (Sukkar et al.): online sequencing settings. The offline decomposition's parameters are the
# env's (the `hap:` section of envs/*.yaml): the env computes the decomposition.
kind: hap
seed_paths: roadmap            # roadmap paths seed the trajectory optimiser (hap-noprior: straight)
online:
  k_nearest: 10
  match_threshold: 0.7    # L2 in C-space
  tsp_time_limit_s: 0.01  # OR-Tools guided local search budget for groups of more than 12
  drop_smallest_subspaces: 0  # the paper dropped the UR5's two smallest; here they hold 33 and 18
                              # poses of real shelf regions, and dropping them left those tasks to
                              # the fallback (5 failed segments instead of 3 on the compare seeds)
