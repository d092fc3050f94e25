# Training settings of the shipped policy assets/policies/ppo-ur5-straight-scratch-w02: PPO from scratch (pointer
# network, 2 envs, 60k env steps of 10-task episodes in fast mode, no demonstrations and no
# full-mode fine-tuning), with the straight-line slot feature from the start (is the straight line
# to each of the 64 nearest candidates free?) and a jerk term of 0.2 s per 1,000 of the paper's
# measure in the training reward: ppo-ur5-straight-scratch's settings with jerk_penalty 0.2.
# Chosen by selection rule v2 (README: "Choosing what ships") on 20 full-mode episodes on seeds
# 6,000,000-6,000,019, which no training, validation or test run touches. It trains with exactly
# these settings:
#   hap-gym train bookshelf-ur5 --config hyperparams/ppo-ur5-straight-scratch-w02.yaml --out runs/ppo-ur5-straight-scratch-w02
env: bookshelf-ur5
algo: ppo
policy: pointer
timesteps: 60000
bc_timesteps: 2000
tasks: 10
envs: 2
seed: 0
straight_free: 64
jerk_penalty: 0.2
subspace: false
hidden: 32
eval_episodes: 4
checkpoint_every: 0
seed_paths: straight
bc:
  epochs: 20
  batch_size: 32
  lr: 0.001
  weight_decay: 0.0
  value_coef: 0.05
  gamma: 0.99
dagger:
  iterations: 4
  decay: 0.5
ppo:
  n_steps: 128
  batch_size: 64
  n_epochs: 4
  learning_rate: 0.001
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  mlp_net_arch:
  - 64
  - 64
fine_tune:
  n_steps: 128
  batch_size: 64
  n_epochs: 4
  learning_rate: 0.0001
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.1
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  mlp_net_arch:
  - 64
  - 64
