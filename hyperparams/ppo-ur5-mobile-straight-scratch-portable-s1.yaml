# Training settings of the shipped policy
# assets/policies/ppo-ur5-mobile-straight-scratch-portable-s1: ppo-ur5-mobile-straight-scratch's
# settings (hyperparams/ppo-ur5-mobile-straight-scratch.yaml) with seed 1 instead of 0 (round 14),
# trained under the portable float pin (README: "The portable pin"; --float-path portable, hap-gym
# train's default), so the weights repeat bit for bit on any x86-64 CPU with the same package
# versions. It trains with exactly these settings:
#   hap-gym train bookshelf-ur5-mobile --config hyperparams/ppo-ur5-mobile-straight-scratch-portable-s1.yaml --float-path portable --out runs/ppo-ur5-mobile-straight-scratch-portable-s1
env: bookshelf-ur5-mobile
algo: ppo
policy: pointer
timesteps: 60000
bc_timesteps: 2000
tasks: 10
envs: 2
seed: 1
straight_free: 32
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
