# The same policy as bc-ur5 with straight-line motion seeds (the seeds ablation).
kind: policy
path: assets/policies/bc-ur5
seed_paths: straight
