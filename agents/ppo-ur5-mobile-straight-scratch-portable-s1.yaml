# ppo-ur5-mobile-straight-scratch's recipe (hyperparams/ppo-ur5-mobile-straight-scratch.yaml) with
# seed 1, trained under the portable float pin (hap-gym train's default since 2026-12-25; README:
# "The portable pin"), so that the command in
# assets/policies/ppo-ur5-mobile-straight-scratch-portable-s1/manifest.json trains these weights bit
# for bit on any x86-64 CPU with the same package versions; round 14, the mobile UR5's bold row
# (README: "The fourteenth round").
kind: policy
path: assets/policies/ppo-ur5-mobile-straight-scratch-portable-s1
seed_paths: straight           # the seeds PPO trained with (flat actions move in straight lines)
