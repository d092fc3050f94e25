# PPO from scratch in fast mode on bookshelf-ur5-mobile, with the straight-line slot feature (is
# the straight line to each of the 32 nearest candidates free?) from the start and a jerk term of
# 0.2 in the training reward; trained by the command in
# assets/policies/ppo-ur5-mobile-straight-scratch/manifest.json (README: "Learned policies").
kind: policy
path: assets/policies/ppo-ur5-mobile-straight-scratch
seed_paths: straight           # the seeds PPO trained with (flat actions move in straight lines)
