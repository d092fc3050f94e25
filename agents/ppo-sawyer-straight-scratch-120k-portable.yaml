# ppo-sawyer-straight-scratch-120k's recipe (hyperparams/ppo-sawyer-straight-scratch-120k.yaml)
# retrained under the portable float pin (hap-gym train's default since 2026-12-25; README: "The
# portable pin"), so that the command in
# assets/policies/ppo-sawyer-straight-scratch-120k-portable/manifest.json trains these weights bit
# for bit on any x86-64 CPU with the same package versions; round 13 (README: "The thirteenth
# round").
kind: policy
path: assets/policies/ppo-sawyer-straight-scratch-120k-portable
seed_paths: straight           # the seeds PPO trained with (flat actions move in straight lines)
