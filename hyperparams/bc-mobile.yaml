# Training settings of the shipped policy assets/policies/bc-mobile (code git:10a81b7):
# every setting its manifest's command resolves to, and its manifest's hyperparameters.
#   hap-gym train bookshelf-ur5-mobile --config hyperparams/bc-mobile.yaml --out runs/bc-mobile
# trains with exactly these settings. The command it was trained with:
#   hap-gym train bookshelf-ur5-mobile --algo bc --subspace --tasks 10 --timesteps 1000 --epochs
#   12 --eval-episodes 4 --no-progress --out runs/bc-mobile4
env: bookshelf-ur5-mobile
algo: bc
policy: pointer
timesteps: 1000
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
  epochs: 12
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
