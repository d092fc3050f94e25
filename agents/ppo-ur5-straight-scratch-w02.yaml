# PPO from scratch in fast mode on bookshelf-ur5, with the straight-line slot feature (is the straight
# line to each of the 64 nearest candidates free?) from the start and a jerk term of 0.2 in the
# training reward; selection rule v2's choice for the UR5 on 20 selection episodes, the bold row
# until the eleventh round (README: "Choosing what ships");
# trained by the command in assets/policies/ppo-ur5-straight-scratch-w02/manifest.json (README: "Learned policies").
kind: policy
path: assets/policies/ppo-ur5-straight-scratch-w02
seed_paths: straight           # the seeds PPO trained with (flat actions move in straight lines)
