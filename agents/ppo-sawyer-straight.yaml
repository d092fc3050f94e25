# PPO fine-tuned in full mode on bookshelf-sawyer from bcppo-sawyer, with the straight-line slot feature
# (is the straight line to each of the 32 nearest candidates free?) and a jerk term of 0.4 in
# the training reward; trained by the command in assets/policies/ppo-sawyer-straight/manifest.json
# (README: "Learned policies").
kind: policy
path: assets/policies/ppo-sawyer-straight
seed_paths: straight           # the seeds PPO trained with (flat actions move in straight lines)
