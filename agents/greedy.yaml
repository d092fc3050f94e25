# Greedy reference: next task = the one whose closest candidate is nearest (L2) in C-space.
kind: greedy
seed_paths: straight
