# robosuite 1.5.2 (MuJoCo), a Panda arm. Not a benchmark of the H3DP paper: the robomimic-style tasks
# most Diffusion Policy users know, for comparing H3DP there too.
name: robosuite
simulator: robosuite
expert: robosuite-scripted
camera: agentview
# robomimic's and Diffusion Policy's rollout cap for Lift, Can and Square (`horizon: 400`).
max_episode_steps: 400
shadows: false
simulator_options: {robot: Panda, controller: OSC_POSE, control_freq: 20}
max_valid_depth_m: 10.0
# Fixed depth range of depth-aware layering (Eq. 1). From agentview the table spans 0.55-2.7 m and
# the gripper and task objects lie at 0.65-1.33 m (all four tasks, 5 seeded layouts each; the Can
# arena's agentview sits farther back). With [0.4, 3.4] the dropped far band starts at 1.4 m for
# N = 1 (2.2 m for N = 3): task objects stay in an encoded band for every N.
depth_range_m: [0.4, 3.4]
# Point clouds (DP3), world frame: the table top is at z = 0.8 (Lift, Stack, Door) and the bins'
# floors near it (Can); the robot's base stands at x = -0.56.  `ideal` keeps what is above the table
# top; `no_ideal` keeps the table surface too.
point_cloud:
  n_points: 512
  crops:
    ideal: [[-0.6, -0.6, 0.805], [0.6, 0.6, 1.6]]
    no_ideal: [[-0.7, -0.7, 0.7], [0.7, 0.7, 1.6]]
cameras:
  agentview: {}
  frontview: {}
  birdview: {}
  sideview: {}
groups:
  robomimic: [lift, pick-place-can]
  robosuite: [stack, door]
# None of these is in the paper; `--tasks all` means every task of the suite.
paper_groups: []
# The per-seed metric: the mean of the k highest evaluation success rates (Section 4.1.1).
top_k: 1
# The paper's benchmark this suite reproduces (results/paper/*.csv); null: not one of the paper's.
benchmark: null
