# PPO fine-tuned in full mode on bookshelf-ur5-mobile from ppo-ur5-mobile, with the straight-line slot feature
# (is the straight line to each of the 32 nearest candidates free?) and a jerk term of 0.2 in
# the training reward; selection rule v2's choice for the mobile UR5 on 60 selection episodes,
# its bold leaderboard row (README: "The eleventh round"); trained by the command in assets/policies/ppo-ur5-mobile-straight/manifest.json
# (README: "Learned policies").
kind: policy
path: assets/policies/ppo-ur5-mobile-straight
seed_paths: straight           # the seeds PPO trained with (flat actions move in straight lines)
