# Training settings of the shipped policy assets/policies/bc-ur5 (code git:1e52f9d):
# every setting its manifest's command resolves to, and its manifest's hyperparameters.
#   hap-gym train bookshelf-ur5 --config hyperparams/bc-ur5.yaml --out runs/bc-ur5
# trains with exactly these settings. The command it was trained with:
#   hap-gym train bookshelf-ur5 --algo bc --tasks 10 --timesteps 1500 --epochs 20 --eval-episodes
#   4 --subspace --no-progress --out runs/bc-ur5-cur
env: bookshelf-ur5
algo: bc
policy: pointer
timesteps: 1500
bc_timesteps: 2000
tasks: 10
envs: 2
seed: 0
subspace: true
hidden: 32
eval_episodes: 4
checkpoint_every: 0
seed_paths: roadmap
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
