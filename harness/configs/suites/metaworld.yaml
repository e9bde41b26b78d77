# Meta-World (metaworld 3.1.1, v3 envs, MuJoCo). Task groups follow the H3DP paper's Table 1 /
# appendix per-task table (results/paper/results_per_task.csv); `easy` is ours, for smoke runs.
name: metaworld
simulator: metaworld
expert: metaworld-scripted
camera: corner2
# (height, width). Paper: 128x128 for Meta-World (Appendix A, "Hyperparameters used for MetaWorld").
image_size: [128, 128]
# Meta-World's own max_path_length.
max_episode_steps: 500
# Shadows cost ~8x in software rendering (5-7 vs ~45 frames/s); depth carries the geometry anyway.
shadows: false
# Pixels farther than this (the far plane behind open sky) read as 0 = "no return", as on a real sensor.
max_valid_depth_m: 10.0
# Fixed workspace depth range for depth-aware layering (docs/design-choices.md, "d_min/d_max"):
# from corner2 the gripper lies at 1.7-1.8 m and task objects/goals at 1.5-2.0 m; with [1.4, 2.6]
# and N=3 the layers are <1.52 m (robot base), 1.52-1.76 (arm), 1.76-2.12 (workspace) and the far
# layer (floor, walls, no return), which Algorithm 1 does not encode.
depth_range_m: [1.4, 2.6]
# Point clouds (DP3): back-projected from depth in the world frame, cropped, farthest-point sampled.
# `ideal` is DP3's protocol: keep robot and task objects, drop the table surface (z = 0) and all
# background; `no_ideal` keeps the table surface and drops only the floor (z = -0.91) and walls.
point_cloud:
  n_points: 512
  crops:
    ideal: [[-0.55, -0.3, 0.01], [0.55, 0.93, 1.0]]
    no_ideal: [[-0.7, -0.3, -0.05], [0.7, 1.2, 1.0]]
cameras:
  # corner2 is mounted upside down in Meta-World's XML; rotate 180 degrees so frames are upright.
  corner2: {rotate_180: true}
  corner: {rotate_180: false}
  corner3: {rotate_180: true}
  corner4: {rotate_180: true}
  topview: {rotate_180: false}
  behindGripper: {rotate_180: false}
  gripperPOV: {rotate_180: false}
groups:
  easy: [reach, button-press-topdown, drawer-open]
  medium: [basketball, bin-picking, box-close, coffee-pull, coffee-push, hammer, peg-insert-side,
           push-wall, soccer, sweep, sweep-into]
  hard: [assembly, hand-insert, pick-out-of-hole, pick-place, push]
  hard++: [shelf-place, disassemble, stick-pull, stick-push, pick-place-wall]
# Groups that make up the paper's Meta-World benchmark (21 tasks).
paper_groups: [medium, hard, hard++]
