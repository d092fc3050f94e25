# Training settings of assets/policies/ppo-ur5-straight-stage1, the first stage of the shipped
# ppo-ur5-straight (shipped as ppo-ur5-straight itself until 2026-12-25; its manifest's command
# named hyperparams/ppo-ur5-straight.yaml, which held exactly these settings): ppo-ur5's weights
# fine-tuned with PPO in full mode (the optimiser and BIT*, the mode that scores) for 24,576 env
# steps, with the straight-line slot feature over the 64 nearest candidates (its weight column
# starts at zero, so the run starts from ppo-ur5's policy) and a jerk term of 0.35 s per 1,000
# of the paper's measure in the training reward. Full mode's BIT* runs on a work budget of
# 200,000 collision-checked states (motion_settings) instead of the env file's 2 s of wall
# clock, so the run repeats bit for bit on any machine (README: "Learned policies"). The second
# stage, hyperparams/ppo-ur5-straight.yaml, starts from these weights. It trains with exactly
# these settings:
#   hap-gym train bookshelf-ur5 --config hyperparams/ppo-ur5-straight-stage1.yaml --out runs/ppo-ur5-straight-stage1
env: bookshelf-ur5
algo: ppo
policy: pointer
timesteps: 24576
bc_timesteps: 2000
tasks: 10
envs: 2
seed: 0
subspace: false
straight_free: 64
jerk_penalty: 0.35
motion: full
motion_settings:
  fallback_max_checks: 200000
init: assets/policies/ppo-ur5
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
  learning_rate: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.1
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  mlp_net_arch:
  - 64
  - 64
