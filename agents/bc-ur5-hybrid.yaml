# The shipped bookshelf-ur5 clone (agents/bc-ur5.yaml) with hybrid motion seeds: straight lines
# within one HAP subspace, roadmap paths to, from and (through home) between subspaces.
kind: policy
path: assets/policies/bc-ur5
seed_paths: hybrid
