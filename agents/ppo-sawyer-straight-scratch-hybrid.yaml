# The shipped bookshelf-sawyer policy ppo-sawyer-straight-scratch (agents/ppo-sawyer-straight-scratch.yaml)
# with hybrid motion seeds: straight lines within one HAP subspace, roadmap paths to, from and
# (through home) between subspaces. The same weights and choices; only the seeds of the moves
# whose straight line is blocked change. The selection rule's choice on the Sawyer (README:
# "The sixth round").
kind: policy
path: assets/policies/ppo-sawyer-straight-scratch
seed_paths: hybrid
