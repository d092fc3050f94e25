# The shipped bookshelf-ur5-mobile policy ppo-ur5-mobile-straight-scratch
# (agents/ppo-ur5-mobile-straight-scratch.yaml) with roadmap motion seeds, as HAP's: inside one
# subspace along its roadmap, into and out of a subspace through its entry node, between
# subspaces through home. The same weights and choices; only the seeds of the moves whose
# straight line is blocked change. The selection rule's choice on the mobile UR5 (README:
# "The sixth round"), the bold row until the eleventh round.
kind: policy
path: assets/policies/ppo-ur5-mobile-straight-scratch
seed_paths: roadmap
