# ManiSkill3 (mani-skill 3.0.1, SAPIEN 3.0.3): the rigid tasks of the H3DP paper's ManiSkill benchmark
# (Appendix A: one 128x128 camera, T_o 2, T_a 8, T_p 16, DDPM 100 steps) and StackCube. The CPU
# physics and renderer (Vulkan through Mesa's lavapipe) run anywhere; the deformable tasks the paper
# took from ManiSkill2 are listed so that tables and `--suite all` say why they are empty.
name: maniskill
simulator: maniskill
expert: maniskill-motionplanning
camera: base_camera
# The longest task cap below; every task names its own (`simulator_options.tasks`).
max_episode_steps: 300
shadows: false
simulator_options:
  sim_backend: cpu
  render_backend: cpu
  # The motion planners' own control mode (ManiSkill's official motion-planning demonstrations are
  # recorded in it): absolute joint targets for the 7 arm joints and the gripper.
  control_mode: pd_joint_pos
  tasks:
    # env_id: ManiSkill's environment; max_episode_steps: the evaluation cap, ManiSkill's Diffusion
    # Policy baseline's for motion-planning demos (100 for PickCube, 300 for PegInsertionSide), and 200
    # for StackCube, whose planned joint-space demos succeed at steps 90-115 (its baseline's 100 cut
    # two thirds of them off); success: `success` is ManiSkill's own info["success"], `grasp` the
    # gripper holding the peg (the paper reports PegInsertionSide at both levels).
    PickCube: {env_id: PickCube-v1, max_episode_steps: 100, success: success}
    StackCube: {env_id: StackCube-v1, max_episode_steps: 200, success: success}
    PegInsertionSide-grasp: {env_id: PegInsertionSide-v1, max_episode_steps: 300, success: grasp}
    PegInsertionSide-align: {env_id: PegInsertionSide-v1, max_episode_steps: 300, success: success}
    # PartNet-Mobility faucets: an asset download (`python -m mani_skill.utils.download_asset
    # partnet_mobility_faucet`) into MS_ASSET_DIR; no motion-planning solution ships for it.
    TurnFaucet: {env_id: TurnFaucet-v1, max_episode_steps: 200, success: success,
                 assets: partnet_mobility/dataset}
    Excavate: {unavailable: "a ManiSkill2 soft-body task (GPU MPM simulation); ManiSkill3 has no such environment"}
    Hang: {unavailable: "a ManiSkill2 soft-body task (GPU MPM simulation); ManiSkill3 has no such environment"}
    Pour: {unavailable: "a ManiSkill2 soft-body task (GPU MPM simulation); ManiSkill3 has no such environment"}
    Fill: {unavailable: "a ManiSkill2 soft-body task (GPU MPM simulation); ManiSkill3 has no such environment"}
# Depth in ManiSkill comes as int16 millimetres; far pixels (nothing within 32.7 m) overflow to
# -32768 and read 0 (no return) here, as beyond this cap.
max_valid_depth_m: 10.0
# Depth-aware layering range. Each task places its own base_camera: PickCube's and StackCube's see
# the cubes and the goal at 0.41-0.67 m (depth of object centres, 3 layouts each), PegInsertionSide's
# the peg at 0.09-0.17 m and the box at 0.51-0.62 m; the table and floor run out to 8.9 m. With
# [0.05, 2.5] the dropped far band starts at 0.87 m for N = 1 and 1.52 m for N = 3: every task object
# stays in an encoded band, the far floor in the dropped one.
depth_range_m: [0.05, 2.5]
# Point clouds (DP3), world frame: the table top is z = 0, the robot base at x = -0.615.
point_cloud:
  n_points: 512
  crops:
    ideal: [[-0.7, -0.6, 0.003], [0.5, 0.6, 0.6]]
    no_ideal: [[-0.7, -0.6, -0.05], [0.5, 0.6, 0.6]]
cameras:
  base_camera: {}
groups:
  rigid: [PegInsertionSide-grasp, PegInsertionSide-align, PickCube, TurnFaucet]
  deformable: [Excavate, Hang, Pour, Fill]
  extra: [StackCube]
paper_groups: [rigid, deformable]
# The per-seed metric: the mean of the k highest evaluation success rates (Section 4.1.1).
top_k: 1
# The paper's benchmark this suite reproduces (results/paper/*.csv); null: not one of the paper's.
benchmark: ManiSkill
