# Random floor: a uniformly random order and random candidate per task, straight seeds.
kind: random
seed_paths: straight
seed: 0
