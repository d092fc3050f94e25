# Sawyer on its pedestal in front of a 2 x 3 bookshelf (the paper's Sawyer experiment, Sec. VI).
name: bookshelf-sawyer
gym_id: hap_gym/Bookshelf-Sawyer-v0
robot:
  urdf: assets/sawyer/sawyer.urdf
  tool_frame: tool_tip
  acceleration_limits: [8.0]      # rad/s^2, all joints
  ik:
    solver: numeric
    restarts: 96
    iterations: 60
    dedupe_tol: 0.05
    seed: 0
base:
  poses: [[0.0, 0.0, 0.60, 0.0]]  # the pedestal (part of the URDF) stands on the floor
home:
  position: [0.48, 0.0, 0.85]
  rpy: [0.0, 1.5707963267948966, 0.0]
shelf:
  front_x: 0.60
  center_y: 0.0
  bottom_z: 0.30
  width: 0.90
  depth: 0.30
  height: 0.96
  thickness: 0.02
  rows: 3
  columns: 2
grid:
  spacing: 0.06
  depths: [0.03, 0.11, 0.19]
  margin: 0.07
  front_plane_offset: 0.05
tasks:
  max_tasks: 30
  default_tasks: 10
  depth_range: [0.04, 0.20]
objects:
  count: [2, 5]
  size_range: [0.04, 0.09]
  height_range: [0.05, 0.14]
  back_band: 0.08
hap:                              # HAP's offline decomposition (hap_gym.config.hap.HAPSpec)
  # paper values (Sec. VI, shared/reference/hap.md); edge_radius and cspace_resolution follow the
  # public reference implementation. Override on the CLI: `decompose ENV --set epsilon=0.4`.
  epsilon: 0.85
  edge_radius: 0.09
  num_roots: 10
  max_subspaces: 1
  min_subspace_size: 10
  coverage_target: 1.0
  c_max: 5.0
  rho: 2.0
  rho_s: 0.02
  zeta: 6.0
  cspace_resolution: 0.05
  metric_c: linf
  metric_t: l2
  seed: 0
motion:                           # hap_gym.motion.MotionSettings; the rest are its defaults
  # tuned on 80 bookshelf-ur5 segments (bench motion seeds 1 and 2, not the benchmark's seed 0):
  # optimiser alone 75 % -> 94 % against 12 waypoints / 40 iterations / TrajOpt's 0.1 and 1.5
  n_waypoints: 16
  max_iterations: 60
  trust_region_initial: 0.3
  trust_shrink: 0.3               # a rejected step cuts the trust region to 30 % (TrajOpt: 10 %)
  trust_expand: 2.0               # an accepted one doubles it (TrajOpt: 1.5)
  # fast mode, tuned on 443 segments of five agents in full mode (episode seeds 1000-1007, not
  # the fidelity benchmark's 0-19): fast exec time +6.0 % -> +1.7 % against full mode's on the
  # segments both modes solve, success agreement 95.9 % -> 98.9 % (13 -> 0 moves that only
  # full mode solves). The Sawyer's 7 joints need more than the UR5's: one via point's two legs
  # often cannot both clear a board where the optimiser pushes the middle of the line aside.
  fast_repair_via_points: 2
  fast_fallback_samples: 2000
  # smoothing passes 4 -> 8 (2026-12-25): on the same tuning seeds, eight agents, the largest
  # fast/full return gap 5.5 % -> 3.7 % (rank correlation 0.976 both); fast mode's taut paths were
  # 8-16 % longer than the optimiser's. The Sawyer's fast-mode policies pin 4, the value they
  # trained with (motion_settings in hyperparams/{ppo,bc,bcppo}-sawyer.yaml).
  fast_smoothing_passes: 8
