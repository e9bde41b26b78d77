# Adroit (gymnasium-robotics 1.4.2 on MuJoCo 3.3.0): the Shadow hand tasks of the H3DP paper's Adroit
# benchmark (Door, Hammer, Pen; Appendix A: one camera, 84x84, N = 4), plus Relocate.
name: adroit
simulator: adroit
expert: adroit-rl
camera: vil_camera
# 3D Diffusion Policy's Adroit runner (the protocol the paper follows): 200-step episodes, success =
# the goal achieved at the last step.
max_episode_steps: 200
success_rule: final
# RL experts' dense reward with the original Adroit tasks' hand-to-object sign (gymnasium-robotics
# 1.2.1-1.4.2 flipped it for Door, Hammer and Relocate; PR #220); `installed` keeps the package's.
simulator_options: {dense_reward: original}
shadows: false
max_valid_depth_m: 10.0
# Depth-aware layering range: from vil_camera the hand, arm and task objects lie at 1.06-1.87 m
# (body origins, 4 tasks x 5 layouts), the table at 1.17-3.4 m. With [0.8, 4.4] the dropped far
# band starts at 2.0 m for N = 1 and 3.2 m for the paper's N = 4: every task object is encoded.
depth_range_m: [0.8, 4.4]
# Point clouds (DP3), world frame: the table top is z = 0 and the floor z = -1; the hand's arm mount
# reaches y = -0.7 and Door's frame y = 0.3. `ideal` keeps what is above the table top.
point_cloud:
  n_points: 512
  crops:
    ideal: [[-0.6, -0.8, 0.005], [0.6, 0.6, 1.0]]
    no_ideal: [[-0.6, -0.8, -0.05], [0.6, 0.6, 1.0]]
cameras:
  # The camera of VRL3's and 3D Diffusion Policy's Adroit observations.
  vil_camera: {}
  fixed: {}
groups:
  adroit: [door, hammer, pen]
  extra: [relocate]
paper_groups: [adroit]
# The per-seed metric: the mean of the k highest evaluation success rates (Section 4.1.1).
top_k: 5
# The paper's benchmark this suite reproduces (results/paper/*.csv); null: not one of the paper's.
benchmark: Adroit
