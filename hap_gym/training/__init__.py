"""Training loops above the agents: datasets from the HAP expert, BC, DAgger, PPO
(sb3-contrib MaskablePPO), `hap-gym train`, and the policy benchmarks."""
