"""robosuite suite: metric depth, upright frames, seeding, scripted experts, the robomimic importer."""

import json

import numpy as np
import pytest
from helpers import rendered_and_ray_cast_depths, write_robomimic_file

pytestmark = pytest.mark.sim

pytest.importorskip("robosuite")
h5py = pytest.importorskip("h5py")


@pytest.fixture(scope="module")
def suite():
    from harness import registry

    return registry.get("suites", "robosuite")()


@pytest.fixture(scope="module")
def lift(suite):
    env = suite.make_env("lift", image_size=(96, 128))
    yield env
    env.close()


def test_observations_are_upright_rgb_d_with_proprio_and_state(lift):
    from harness.suites.robosuite import state_view

    obs = lift.reset(3)
    assert obs["rgb"].shape == (96, 128, 3) and obs["rgb"].dtype == np.uint8
    assert obs["depth"].shape == (96, 128) and obs["depth"].dtype == np.float32
    view = state_view("lift", obs["state"])
    robot = lift.robosuite_env.robots[0]
    np.testing.assert_allclose(obs["proprio"][:3], lift.data.site_xpos[robot.eef_site_id["right"]], atol=1e-6)
    assert obs["proprio"].shape == (9,) and obs["state"].shape == (16,)
    # Upright: world "up" points up the image, and the cube is seen where the camera model puts it.
    camera = lift.camera_model()
    world_to_cam = np.linalg.inv(camera.cam_to_world)

    def pixel(point):
        p = world_to_cam[:3, :3] @ point + world_to_cam[:3, 3]
        return camera.intrinsics[:2] @ (p / p[2])

    cube = view["cube_pos"]
    assert pixel(cube + [0, 0, 0.2])[1] < pixel(cube)[1] - 5
    u, v = np.round(pixel(cube)).astype(int)
    cube_depth = (world_to_cam[:3, :3] @ cube + world_to_cam[:3, 3])[2]
    # The cube's near face: in front of its centre by at most its half-diagonal (2.8 cm) plus slant.
    assert -0.045 < obs["depth"][v, u] - cube_depth < 0.0
    assert obs["rgb"][v, u, 0] > 1.5 * obs["rgb"][v, u, 1]  # robosuite's red cube


def test_depth_is_metric_against_ray_casts_of_the_visual_meshes(lift):
    from harness.suites.robosuite import VISIBLE_GEOM_GROUPS

    lift.reset(5)
    obs, _, _ = lift.step(np.zeros(7))
    rendered, truth = rendered_and_ray_cast_depths(lift, obs["depth"], visible_groups=VISIBLE_GEOM_GROUPS)
    valid = np.isfinite(truth) & (rendered > 0)
    assert valid.mean() > 0.9
    error = np.abs(rendered[valid] - truth[valid])
    assert np.median(error) < 1e-4, np.median(error)
    assert np.mean(error < 1e-3) > 0.95


def test_layout_is_a_function_of_the_seed_alone(lift):
    first = lift.reset(11)
    lift.reset(12)
    for _ in range(5):
        lift.step(np.ones(7))
    again = lift.reset(11)
    np.testing.assert_array_equal(first["state"], again["state"])
    np.testing.assert_array_equal(first["rgb"], again["rgb"])
    other = lift.reset(12)
    assert np.linalg.norm(other["state"][9:11] - first["state"][9:11]) > 1e-3  # the cube moved


def test_every_env_of_a_task_builds_the_same_model(suite, lift):
    """robosuite draws object sizes when it builds a model; a fresh env must draw the same ones."""
    fresh = suite.make_env("lift", render=False)
    try:
        np.testing.assert_array_equal(fresh.reset(11)["state"], lift.reset(11)["state"])
        np.testing.assert_array_equal(fresh.model.geom_size, lift.model.geom_size)
    finally:
        fresh.close()


def test_point_clouds_come_from_the_same_depth_and_keep_the_cube(suite, lift):
    from harness.suites.pointcloud import PointCloudSpec
    from harness.suites.robosuite import state_view

    spec = PointCloudSpec.from_config(suite.config.point_cloud)
    env = suite.make_env("lift", image_size=(84, 84))
    try:
        obs = env.reset(2)
    finally:
        env.close()
    cloud = obs["point_cloud_ideal"]
    assert cloud.shape == (spec.n_points, 3)
    low, high = spec.crops["ideal"]
    assert np.all(cloud >= np.array(low) - 1e-6) and np.all(cloud <= np.array(high) + 1e-6)
    cube = state_view("lift", obs["state"])["cube_pos"]
    assert np.min(np.linalg.norm(cloud - cube, axis=1)) < 0.03


@pytest.mark.slow  # whole expert episodes, rendered, on every task
@pytest.mark.parametrize("task", ["lift", "stack", "pick-place-can", "door"])
def test_scripted_expert_succeeds(suite, task):
    from harness.data.collect import expert_success

    stats = expert_success(suite, task, attempts=3, seed=0)
    assert stats.successes == 3, stats


def _record_robomimic_file(suite, path, episodes=2):
    """A file in robomimic's layout, written from our scripted Lift expert in robosuite itself."""
    from harness.data.collect import make_expert

    _, expert = make_expert(suite, None, "lift")
    env = suite.make_env("lift", render=False)
    sim = env.robosuite_env.sim
    with h5py.File(path, "w") as file:
        data = file.create_group("data")
        data.attrs["env_args"] = json.dumps({"env_name": "Lift", "type": 1, "env_kwargs": {"robots": ["Panda"]}})
        for index in range(episodes):
            obs = env.reset(100 + index)
            expert.reset()
            states, actions = [], []
            for _ in range(env.max_episode_steps):
                action = expert.act(obs)
                states.append(sim.get_state().flatten())
                actions.append(action)
                obs, success, _ = env.step(action)
                if success:
                    break
            demo = data.create_group(f"demo_{index}")
            demo.attrs["model_file"] = sim.model.get_xml()
            demo.attrs["num_samples"] = len(actions)
            demo.create_dataset("states", data=np.array(states))
            demo.create_dataset("actions", data=np.array(actions))
    env.close()


@pytest.mark.slow  # records demos, then replays them to RGB-D
def test_robomimic_import_replays_states_to_our_rgb_d(suite, tmp_path):
    from harness.data.demo_store import DemoDataset
    from harness.data.robomimic_import import import_robomimic

    source = tmp_path / "lift.hdf5"
    _record_robomimic_file(suite, source)
    result = import_robomimic(suite, source, tmp_path / "imported.zarr", image_size=(64, 64), progress=False)
    assert (result.task, result.demos, result.successes) == ("lift", 2, 2)
    dataset = DemoDataset(tmp_path / "imported.zarr")
    with h5py.File(source, "r") as file:
        actions = np.asarray(file["data/demo_1/actions"])
    first, stop = dataset.episode_bounds(1)
    np.testing.assert_allclose(dataset.read("action", first, stop), actions, atol=1e-6)
    # The first frame of demo 0 is what a live reset with its seed renders (to one intensity level in
    # a few pixels: the renderer rounds the same scene slightly differently).
    env = suite.make_env("lift", image_size=(64, 64))
    try:
        live = env.reset(100)
    finally:
        env.close()
    np.testing.assert_allclose(dataset.read("state", 0, 1)[0], live["state"], atol=1e-6)
    replayed = dataset.read("rgb", 0, 1)[0].astype(int)
    assert np.abs(replayed - live["rgb"]).max() <= 1 and np.mean(replayed != live["rgb"]) < 1e-3
    np.testing.assert_allclose(dataset.read("depth", 0, 1)[0], live["depth"], atol=2e-3)
    # Same file, same store: the content hash is a function of the file.
    again = import_robomimic(suite, source, tmp_path / "again.zarr", image_size=(64, 64), progress=False)
    assert again.content_hash == result.content_hash


def test_robomimic_file_from_another_model_is_one_clear_error(suite, tmp_path, capsys):
    from harness.cli import main

    source = write_robomimic_file(tmp_path / "other.hdf5", steps=5, state_dim=33)
    out = tmp_path / "out.zarr"
    assert main(["import-robomimic", str(source), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "another robosuite model" in err[0], err
    assert not out.exists()
    assert main(["import-robomimic", str(tmp_path / "missing.hdf5"), "--out", str(out)]) == 2
    assert "no such file" in capsys.readouterr().err


@pytest.mark.slow
def test_harness_run_on_robosuite_end_to_end(tmp_path, capsys):
    """Demos from the scripted expert, training and evaluation through the one runner, and its record."""
    from harness.cli import main
    from harness.runs import read_record

    rc = main(["run", "--suite", "robosuite", "--budget", "smoke", "--tasks", "lift", "--policies", "dp",
               "--out", str(tmp_path / "runs"), "--data", str(tmp_path / "data"), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    record = read_record(tmp_path / "runs/robosuite/lift/dp/smoke/seed_0/run.json")
    assert record.status == "complete" and len(record.evaluations) == 11
    assert record.suite_config.simulator_options == {"robot": "Panda", "controller": "OSC_POSE", "control_freq": 20}
    assert record.simulator_versions["robosuite"] == "1.5.2"
