# Training settings of the shipped policy assets/policies/ppo-sawyer-straight: bcppo-sawyer's weights
# fine-tuned with PPO in full mode (the optimiser and BIT*, the mode that scores) for 24,576 env
# steps, with the straight-line slot feature over the 32 nearest candidates (its weight column
# starts at zero, so the run starts from bcppo-sawyer's policy) and a jerk term of 0.4 s per 1,000
# of the paper's measure in the training reward (W 0.4 and seed 2 chosen among seven candidates
# on the selection seeds: README, "The straight-line feature"). Full mode's BIT* runs on a work
# budget of 200,000 collision-checked states (motion_settings) instead of the env file's 2 s of
# wall clock (about 2 s on the 2-core reference machine), so the run repeats bit for bit on any
# machine (README: "Learned policies"). It trains with exactly these settings:
#   hap-gym train bookshelf-sawyer --config hyperparams/ppo-sawyer-straight.yaml --out runs/ppo-sawyer-straight
env: bookshelf-sawyer
algo: ppo
policy: pointer
timesteps: 24576
bc_timesteps: 2000
tasks: 10
envs: 2
seed: 2
subspace: false
straight_free: 32
jerk_penalty: 0.4
motion: full
motion_settings:
  fallback_max_checks: 200000
init: assets/policies/bcppo-sawyer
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
