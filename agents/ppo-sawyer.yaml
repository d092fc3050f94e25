# PPO from scratch on bookshelf-sawyer: the pointer policy after 60,000 fast-mode steps, trained by the
# command in assets/policies/ppo-sawyer/manifest.json (README: "Learned policies").
kind: policy
path: assets/policies/ppo-sawyer
seed_paths: straight           # the seeds PPO trained with (flat actions move in straight lines)
