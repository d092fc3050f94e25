# PPO from scratch on bookshelf-ur5: the pointer policy after 60,000 fast-mode steps, trained by
# the command in assets/policies/ppo-ur5/manifest.json (README: "Learned policies").
kind: policy
path: assets/policies/ppo-ur5
seed_paths: straight           # the seeds PPO trained with (flat actions move in straight lines)
