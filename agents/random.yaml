# Random floor: a uniformly random order and random candidate per task, straight seeds.
kind: random
seeds: straight
seed: 0
