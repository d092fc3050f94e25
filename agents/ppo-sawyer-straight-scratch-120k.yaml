# PPO from scratch in fast mode on bookshelf-sawyer: ppo-sawyer-straight-scratch's recipe trained
# for 120,000 env steps (twice its budget); selection rule v2's choice for the Sawyer on 60
# selection episodes, its bold leaderboard row (README: "The twelfth round"); trained by the
# command in assets/policies/ppo-sawyer-straight-scratch-120k/manifest.json (README: "Learned policies").
kind: policy
path: assets/policies/ppo-sawyer-straight-scratch-120k
seed_paths: straight           # the seeds PPO trained with (flat actions move in straight lines)
