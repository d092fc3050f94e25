# PPO fine-tuned in full mode on bookshelf-ur5 in two stages, with the straight-line slot
# feature (is the straight line to each of the 64 nearest candidates free?): stage 1
# (assets/policies/ppo-ur5-straight-stage1) from ppo-ur5 for 24,576 steps with a jerk term of
# 0.35 in the training reward, stage 2 from stage 1 for 4,864 steps with a jerk term of 0.5;
# trained by the command in assets/policies/ppo-ur5-straight/manifest.json (README: "Learned
# policies").
kind: policy
path: assets/policies/ppo-ur5-straight
seed_paths: straight           # the seeds PPO trained with (flat actions move in straight lines)
