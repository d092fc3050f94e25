# Training settings of the shipped policy assets/policies/bcppo-sawyer: BC+PPO on the Sawyer. BC
# clones the RoboTSP baseline's actions (expert: robotsp; 8,000 fast-mode steps of 10-task
# episodes, 20 epochs), then PPO fine-tunes the clone for 60,000 fast-mode steps with the
# fine_tune settings (learning rate 1e-4, clip 0.1, no entropy bonus), 2 envs, straight seeds.
# Chosen among three BC+PPO runs by 20 full-mode episodes on seeds 6,000,000-6,000,019 (README:
# "Learned policies"). Trained at git:74cb137 (the manifest says -dirty: this file, its agent file
# and the README were not yet committed; no code differed). It trains with exactly these settings:
#   hap-gym train bookshelf-sawyer --config hyperparams/bcppo-sawyer.yaml --out runs/bcppo-sawyer
env: bookshelf-sawyer
algo: bc+ppo
expert: robotsp
policy: pointer
timesteps: 60000
bc_timesteps: 8000
tasks: 10
envs: 2
seed: 0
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
