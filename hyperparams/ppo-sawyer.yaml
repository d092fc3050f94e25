# Training settings of the shipped policy assets/policies/ppo-sawyer: PPO from scratch (pointer
# network, 2 envs, 60k env steps of 10-task episodes in fast mode; the Sawyer's retuned fast mode of
# code 40b8cf8, trained at git:da77465). Seed 2 of seeds 0, 1 and 2, chosen by 20 full-mode episodes
# on seeds 6,000,000-6,000,019, which no training, validation or test run touches (README:
# "Learned policies"). It trains with exactly these settings:
#   hap-gym train bookshelf-sawyer --config hyperparams/ppo-sawyer.yaml --out runs/ppo-sawyer
env: bookshelf-sawyer
algo: ppo
policy: pointer
timesteps: 60000
bc_timesteps: 2000
tasks: 10
envs: 2
seed: 2
subspace: false
# The env file's fast_smoothing_passes was 4 when this policy trained; it is 8 since 2026-12-25,
# so the run pins 4 and repeats bit for bit.
motion_settings:
  fast_smoothing_passes: 4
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
