# BC+PPO on bookshelf-sawyer: the pointer policy cloned from RoboTSP's actions, then fine-tuned by
# PPO for 60,000 fast-mode steps; trained by the command in
# assets/policies/bcppo-sawyer/manifest.json (README: "Learned policies").
kind: policy
path: assets/policies/bcppo-sawyer
seed_paths: straight           # the seeds PPO trained with (flat actions move in straight lines)
