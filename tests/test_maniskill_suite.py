"""ManiSkill suite: metric depth (the int16 overflow read as no return), the camera model, seeded
layouts (object sizes included), the motion-planning expert through collection, and the tasks that
cannot run here listed with their reason."""

import numpy as np
import pytest

# ManiSkill's CPU physics and Vulkan rendering, motion planning and an end-to-end run: minutes.
pytestmark = [pytest.mark.sim, pytest.mark.slow]

pytest.importorskip("mani_skill")


@pytest.fixture(scope="module")
def suite():
    from harness import registry

    return registry.get("suites", "maniskill")()


@pytest.fixture(scope="module")
def pick_cube(suite):
    env = suite.make_env("PickCube", image_size=(96, 128))
    yield env
    env.close()


def test_int16_millimetres_become_metres_with_overflow_and_far_pixels_as_no_return():
    from harness.suites.maniskill import depth_metres

    raw = np.array([[[-32768], [0], [512]], [[1500], [12000], [32767]]], dtype=np.int16)
    np.testing.assert_array_equal(depth_metres(raw, 10.0), np.array([[0, 0, 0.512], [1.5, 0, 0]], dtype=np.float32))


def test_observations_and_metric_depth_where_the_camera_model_projects_the_cube(pick_cube):
    obs = pick_cube.reset(1_000_000_000)
    assert obs["rgb"].shape == (96, 128, 3) and obs["rgb"].dtype == np.uint8
    assert obs["depth"].shape == (96, 128) and obs["depth"].dtype == np.float32
    assert obs["proprio"].shape == (29,)  # qpos 9, qvel 9, tcp pose 7, goal position 3, grasped 1
    env = pick_cube.unwrapped
    np.testing.assert_allclose(obs["proprio"][:9], env.agent.robot.get_qpos()[0].numpy(), atol=1e-6)
    np.testing.assert_allclose(obs["proprio"][25:28], env.goal_site.pose.p[0].numpy(), atol=1e-6)
    camera = pick_cube.camera_model()
    world_to_cam = np.linalg.inv(camera.cam_to_world)
    # The centre of the cube's top face, projected by our model, is where the renderer sees that face.
    top = env.cube.pose.p[0].numpy() + [0.0, 0.0, env.cube_half_size]
    in_camera = world_to_cam[:3, :3] @ top + world_to_cam[:3, 3]
    u, v = np.round(camera.intrinsics[:2] @ (in_camera / in_camera[2])).astype(int)
    assert abs(obs["depth"][v, u] - in_camera[2]) < 0.01, (obs["depth"][v, u], in_camera[2])
    assert obs["rgb"][v, u, 0] > 1.5 * obs["rgb"][v, u, 2]  # the red cube
    # The table top (z = 0) around the cube: back-projected pixels lie on it.
    from harness.suites.pointcloud import backproject

    points = backproject(obs["depth"], camera)
    near = points[np.linalg.norm(points[:, :2] - top[:2], axis=1) < 0.08]
    on_table = near[near[:, 2] < 0.01]
    # Depth is whole millimetres; a half-pixel error in the principal point read 4-5 mm.
    assert len(on_table) > 20 and np.median(np.abs(on_table[:, 2])) < 0.001 and np.abs(on_table[:, 2]).max() < 0.003
    assert set(obs) >= {"point_cloud_ideal", "point_cloud_no_ideal"}
    assert obs["point_cloud_ideal"][:, 2].min() > 0.0  # above the table top


def test_a_seed_fixes_the_layout_and_the_objects_sizes(suite):
    env = suite.make_env("PegInsertionSide-align", render=False)
    try:
        def layout(seed):
            state = env.reset(seed)["state"]
            return state, env.unwrapped.peg_half_sizes[0].numpy().copy()

        first, first_peg = layout(1_000_000_003)
        other, other_peg = layout(1_000_000_004)
        again, again_peg = layout(1_000_000_003)
        np.testing.assert_array_equal(first, again)
        np.testing.assert_array_equal(first_peg, again_peg)  # drawn when the scene is built
        assert not np.array_equal(first_peg, other_peg) and not np.array_equal(first, other)
        # Each task names its cap (PegInsertionSide's 300 is the suite's); report captions read it.
        assert env.max_episode_steps == suite.episode_cap("PegInsertionSide-align") == 300
    finally:
        env.close()
    assert suite.episode_cap("PickCube") == 100 < suite.config.max_episode_steps


def test_the_motion_planned_expert_demonstrates_pick_cube_through_collection(suite, tmp_path):
    from harness.data.collect import collect
    from harness.data.demo_store import DemoDataset

    result = collect(suite, "PickCube", 2, 0, tmp_path / "pick.zarr", image_size=(32, 32), progress=False)
    assert result.stats.successes == 2 and result.stats.attempts <= 3
    store = DemoDataset(tmp_path / "pick.zarr")
    assert store.attrs["expert"] == "maniskill-motionplanning" and store.attrs["expert_kind"] == "motion-planned"
    assert store.arrays["action"].shape[1] == 8 and store.arrays["rgb"].shape[1:] == (32, 32, 3)
    assert store.attrs["simulator_options"]["control_mode"] == "pd_joint_pos"


def test_tasks_that_cannot_run_here_are_listed_with_their_reason(suite, tmp_path, capsys, monkeypatch):
    from harness.cli import main

    assert "soft-body" in suite.task_unavailable("Hang") and suite.task_unavailable("PickCube") is None
    monkeypatch.setenv("MS_ASSET_DIR", str(tmp_path / "no-assets"))
    assert "download_asset" in suite.task_unavailable("TurnFaucet")
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--suite", "maniskill", "--tasks", "Hang,Fill"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: nothing to run here: task maniskill/Hang: a ManiSkill2 ")
    assert list(tmp_path.iterdir()) == []


def test_harness_run_trains_and_evaluates_on_pick_cube_end_to_end(tmp_path, capsys):
    """The production path at the smoke budget: motion-planned demos, training, closed-loop
    evaluation in ManiSkill, the record and the report."""
    from harness.cli import main
    from harness.runs import read_record

    out = tmp_path / "runs"
    assert main(["run", "--suite", "maniskill", "--tasks", "PickCube", "--budget", "smoke", "--policies", "dp",
                 "--out", str(out), "--data", str(tmp_path / "data"), "--quiet"]) == 0
    record = read_record(out / "maniskill" / "PickCube" / "dp" / "smoke" / "seed_0" / "run.json")
    assert record.status == "complete" and record.suite_config.simulator_options["control_mode"] == "pd_joint_pos"
    assert record.dataset.expert_success_rate > 0 and len(record.evaluations) >= 2
    assert "PickCube" in capsys.readouterr().out
    # The tables say why the paper's ManiSkill columns stay partly empty here.
    tables = (out / "report" / "tables.md").read_text()
    assert "Not run here: maniskill Excavate, maniskill Hang, maniskill Pour, maniskill Fill (a ManiSkill2" in tables


def _record_in_maniskills_format(directory, seeds, control_mode="pd_joint_pos"):
    """Episodes written by ManiSkill's own RecordEpisode wrapper: its motion-planning solution for
    PickCube, as ManiSkill records its official demonstrations (in another control mode: still steps)."""
    from mani_skill.examples.motionplanning.panda.solutions import solvePickCube
    from mani_skill.utils.wrappers.record import RecordEpisode

    from harness.suites.maniskill import import_maniskill

    gym = import_maniskill()
    env = RecordEpisode(gym.make("PickCube-v1", obs_mode="none", control_mode=control_mode, sim_backend="cpu",
                                 render_backend="cpu", max_episode_steps=100),
                        str(directory), save_video=False, trajectory_name="trajectory", source_type="motionplanning")
    try:
        for seed in seeds:
            if control_mode == "pd_joint_pos":
                solvePickCube(env, seed=seed, debug=False, vis=False)
            else:  # the planners act in joint targets only: a few still steps in this mode
                env.reset(seed=seed)
                for _ in range(3):
                    env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    finally:
        env.close()
    return directory / "trajectory.h5"


def test_maniskill_trajectory_files_import_to_rgb_d_demos_from_their_recorded_states(suite, tmp_path, capsys):
    import h5py

    from harness.cli import main
    from harness.data.demo_store import DemoDataset
    from harness.data.maniskill_import import _state_at

    recorded = _record_in_maniskills_format(tmp_path / "demos", seeds=(11, 12))
    assert main(["import-maniskill", str(recorded), "--out", str(tmp_path / "pick.zarr"), "--image-size", "32x32",
                 "--quiet"]) == 0
    assert "2 PickCube demos (2 end in success)" in capsys.readouterr().out
    store = DemoDataset(tmp_path / "pick.zarr")
    env = suite.make_env("PickCube", image_size=(32, 32))
    try:
        with h5py.File(recorded) as file:
            actions = np.asarray(file["traj_0"]["actions"])
            cube = np.asarray(file["traj_0"]["env_states"]["actors"]["cube"])
            env.reset(11)
            obs = env.observe_state(_state_at(file["traj_0"]["env_states"], 30))
        first = slice(0, int(store.episode_ends[0]))
        np.testing.assert_array_equal(store.arrays["action"][first], actions)
        assert list(store.episode_seeds) == [11, 12] and store.attrs["expert_kind"] == "imported"
        # Frames come from the recorded states: step 30's stored frame is that state rendered, with
        # the cube where the file puts it.
        np.testing.assert_allclose(env.unwrapped.cube.pose.p[0].numpy(), cube[30, :3], atol=1e-6)
        np.testing.assert_array_equal(store.arrays["rgb"][30], obs["rgb"])
        # Stored depth is integer millimetres (the store's depth_scale), which ManiSkill's already is.
        np.testing.assert_allclose(store.arrays["depth"][30] / store.attrs["depth_scale"], obs["depth"], atol=1e-6)
    finally:
        env.close()


def test_a_file_in_another_control_mode_or_task_is_refused_before_any_work(suite, tmp_path, capsys):
    from harness.cli import main

    recorded = _record_in_maniskills_format(tmp_path / "delta", seeds=(5,), control_mode="pd_joint_delta_pos")
    assert main(["import-maniskill", str(recorded), "--out", str(tmp_path / "x.zarr")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "control mode 'pd_joint_delta_pos'" in err[0] and "acts in 'pd_joint_pos'" in err[0]
    assert main(["import-maniskill", str(recorded), "--task", "StackCube", "--out", str(tmp_path / "x.zarr")]) == 2
    assert "records PickCube-v1, which is not task 'StackCube'" in capsys.readouterr().err
    assert not (tmp_path / "x.zarr").exists()
