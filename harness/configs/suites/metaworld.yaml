# Meta-World (metaworld 3.1.1, v3 envs, MuJoCo). Task groups follow the H3DP paper's Table 1 /
# appendix per-task table (results/paper/results_per_task.csv); `easy` is ours, for smoke runs.
name: metaworld
simulator: metaworld
expert: metaworld-scripted
camera: corner2
# Image size is the budget's (`image_size`; the `paper` budget gives Appendix A's 128x128).
# Evaluation episode cap of the protocol the paper follows: 3D Diffusion Policy's Meta-World runner
# stops every episode after 200 steps (Meta-World's own max_path_length, 500, would inflate every
# method). A budget may lower it (`eval.max_episode_steps`), never silently raise it.
max_episode_steps: 200
# Shadows cost ~8x in software rendering (5-7 vs ~45 frames/s); depth carries the geometry anyway.
shadows: false
# Pixels farther than this (the far plane behind open sky) read as 0 = "no return", as on a real sensor.
max_valid_depth_m: 10.0
# Fixed depth range [d_min, d_max] of depth-aware layering (Eq. 1) and of the depth channel
# (docs/design-choices.md, "d_min/d_max"). Algorithm 1 drops the far band N, which starts at
# d_min + N/(N+2) (d_max - d_min): nearest, 2.6 m, for N = 1. From corner2 the table, walls and
# robot lie at 1.1-2.58 m and task objects and goal markers at 1.14-2.48 m (24 tasks, expert
# rollouts), so for every N the dropped band holds only floor and no-return pixels, and N = 1 is
# "w/o depth layering" (one band: the scene). N = 3 bands: <1.76 m, 1.76-2.48, 2.48-3.56, dropped.
depth_range_m: [1.4, 5.0]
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
  # 3D Diffusion Policy's Meta-World wrapper moves corner2 closer (model.cam_pos[2] = [0.6, 0.295, 0.8],
  # its MetaWorldEnv); `--camera corner2-dp3` renders demos and evaluations from there.
  # Closer to the table, it sees task objects and goals at 0.6-1.3 m, so it has its own layering range:
  # [0.5, 3.5] keeps them in an encoded band for N = 1..6 (the dropped band starts at 1.5 m for N = 1),
  # while links of the arm farther than 1.5 m may fall into it (tests/test_fidelity_layering_sim.py).
  corner2-dp3: {model_camera: corner2, pos: [0.6, 0.295, 0.8], rotate_180: true, depth_range_m: [0.5, 3.5]}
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
# The per-seed metric: the mean of the k highest evaluation success rates (Section 4.1.1).
top_k: 5
# The paper's benchmark this suite reproduces (results/paper/*.csv); null: not one of the paper's.
benchmark: MetaWorld
