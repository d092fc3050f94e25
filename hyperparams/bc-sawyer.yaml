# Training settings of the shipped policy assets/policies/bc-sawyer (code git:40b8cf8, the
# Sawyer's retuned fast mode): every setting its manifest's command resolves to, and its
# manifest's hyperparameters. It was trained with exactly these settings by
#   hap-gym train bookshelf-sawyer --config hyperparams/bc-sawyer.yaml --out runs/bc-sawyer
env: bookshelf-sawyer
algo: bc
policy: pointer
timesteps: 1000
bc_timesteps: 2000
tasks: 10
envs: 2
seed: 0
subspace: true
# The env file's fast_smoothing_passes was 4 when this policy trained; it is 8 since 2026-12-25,
# so the run pins 4 and repeats bit for bit.
motion_settings:
  fast_smoothing_passes: 4
hidden: 32
eval_episodes: 4
checkpoint_every: 0
seed_paths: roadmap
bc:
  epochs: 15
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
  learning_rate: 0.0003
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
