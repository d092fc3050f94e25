# PPO fine-tuned in full mode on bookshelf-ur5 from ppo-ur5, with the straight-line slot feature
# (is the straight line to each of the 64 nearest candidates free?) and a jerk term of 0.35 in
# the training reward; trained by the command in assets/policies/ppo-ur5-straight/manifest.json
# (README: "Learned policies").
kind: policy
path: assets/policies/ppo-ur5-straight
seed_paths: straight           # the seeds PPO trained with (flat actions move in straight lines)
