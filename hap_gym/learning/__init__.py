"""Learned sequencing policies: slot features, the pointer actor-critic, safe checkpoints and
inference. Torch is imported by the submodules only, so `import hap_gym` works without it.

- `features`: per-(task, candidate) slot features from an observation (flat or structured), and
  the optional HAP-subspace feature computed from the env's public `decomposition`.
- `networks`: the pointer actor-critic (`PointerNet`) and its sb3-contrib MaskablePPO policy.
- `checkpoint`: weights as safetensors + a JSON manifest; never pickle, never an SB3 `.zip`.
- `inference`: a loaded policy that maps an observation to an action index.
- `seeds`: roadmap motion seeds for a chosen configuration (or a straight line).
"""
