# RoboTSP (Suarez-Ruiz et al., ICRA 2018), defaults of the public implementation:
# task-space 2-opt tour, then optimal configuration assignment over the layered graph with the
# weighted max metric w = 1 / qdot_max. Moves use the shared motion pipeline with straight seeds.
kind: robotsp
seed_paths: straight
