"""Adroit suite: metric depth, seeding, the final-step success rule; RL experts trained with
stable-baselines3 (tiny budgets: the code path, not an expert's quality)."""

import dataclasses
import json

import numpy as np
import pytest
from helpers import rendered_and_ray_cast_depths

pytestmark = pytest.mark.sim

pytest.importorskip("gymnasium_robotics")


@pytest.fixture(scope="module")
def suite():
    from harness import registry

    return registry.get("suites", "adroit")()


@pytest.fixture(scope="module")
def door(suite):
    env = suite.make_env("door", image_size=(84, 84))
    yield env
    env.close()


def test_observations_and_metric_depth(door):
    obs = door.reset(4)
    assert obs["rgb"].shape == (84, 84, 3) and obs["depth"].shape == (84, 84)
    assert obs["state"].shape == (39,) and obs["proprio"].shape == (28,) and door.action_dim == 28
    np.testing.assert_allclose(obs["proprio"], door.data.qpos[:28], atol=1e-6)
    rendered, truth = rendered_and_ray_cast_depths(door, obs["depth"])
    assert np.mean(np.isfinite(truth) == (rendered > 0)) > 0.99
    valid = np.isfinite(truth) & (rendered > 0)
    error = np.abs(rendered[valid] - truth[valid])
    assert valid.mean() > 0.5 and np.median(error) < 1e-4 and np.mean(error < 1e-3) > 0.95


def test_layout_is_a_function_of_the_seed_alone(door):
    first = door.reset(21)
    door.reset(22)
    for _ in range(5):
        door.step(np.ones(28))
    again = door.reset(21)
    np.testing.assert_array_equal(first["state"], again["state"])
    np.testing.assert_array_equal(first["rgb"], again["rgb"])
    assert not np.allclose(door.reset(22)["state"], first["state"])


def _door_setter(door, open_from: int, open_until: int):
    """An actor that holds still and, between two steps, sets the door's hinge open (the simulator's
    own success check then decides)."""
    hinge = door.model.jnt_qposadr[door.model.joint("door_hinge").id]
    step = {"t": 0}

    def act(obs):
        door.data.qpos[hinge] = 1.5 if open_from <= step["t"] < open_until else 0.0
        step["t"] += 1
        return np.zeros(28)

    return act


def test_episodes_run_to_the_cap_and_score_the_last_step(door):
    from harness.suites.rollout import run_episode

    assert door.success_rule == "final" and door.max_episode_steps == 200
    opened_then_closed = run_episode(door, _door_setter(door, 5, 150), seed=1)
    assert opened_then_closed.length == 200 and not opened_then_closed.success
    open_at_the_end = run_episode(door, _door_setter(door, 150, 10**6), seed=1)
    assert open_at_the_end.length == 200 and open_at_the_end.success


def test_door_dense_reward_is_the_original_tasks(suite):
    """The original Door reward (Rajeswaran et al. 2018, gymnasium-robotics' docs): -0.1 |palm - handle|
    - 0.1 (hinge - 1.57)^2 - 1e-5 |qvel|^2, +2 past 0.2 rad, +8 past 1.0, +10 past 1.35; the installed
    1.4.2 pays +0.1 |palm - handle| instead."""
    env = suite.make_env("door", render=False)
    raw = env._env
    env.reset(3)
    rng = np.random.default_rng(0)
    for t in range(12):
        if t == 6:  # open the door past every bonus threshold
            raw.data.qpos[raw.door_hinge_addrs] = 1.4
        _, _, info = env.step(rng.uniform(-1, 1, 28))
        palm, handle = raw.data.site_xpos[raw.grasp_site_id], raw.data.site_xpos[raw.handle_site_id]
        hinge = float(raw.data.qpos[raw.door_hinge_addrs])
        expected = (-0.1 * np.linalg.norm(palm - handle) - 0.1 * (hinge - 1.57) ** 2
                    - 1e-5 * np.sum(raw.data.qvel ** 2) + 2 * (hinge > 0.2) + 8 * (hinge > 1.0) + 10 * (hinge > 1.35))
        assert info["reward"] == pytest.approx(expected, abs=1e-9)
    env.close()


@pytest.mark.parametrize("task", ["hammer", "relocate", "pen"])
def test_installed_reward_differs_only_in_the_approach_sign(task):
    from harness import registry
    from harness.suites.base import SuiteConfig

    config = SuiteConfig.packaged("adroit")
    installed = registry.get("suites", "adroit")(
        dataclasses.replace(config, simulator_options={"dense_reward": "installed"}))
    a, b = registry.get("suites", "adroit")(config).make_env(task, render=False), installed.make_env(task, render=False)
    a.reset(5), b.reset(5)
    action = np.random.default_rng(1).uniform(-1, 1, a.action_dim)
    (_, _, fixed), (_, _, as_installed) = a.step(action), b.step(action)
    raw = a._env
    distance = (0.0 if task == "pen" else
                np.linalg.norm(raw.data.site_xpos[raw.S_grasp_site_id] - raw.data.xpos[raw.obj_body_id]))
    assert fixed["reward"] == pytest.approx(as_installed["reward"] - 0.2 * distance, abs=1e-9)
    a.close(), b.close()
    with pytest.raises(Exception, match="dense_reward 'flipped' is not one of original, installed"):
        registry.get("suites", "adroit")(dataclasses.replace(config, simulator_options={"dense_reward": "flipped"}))


@pytest.mark.slow  # trains, resumes and collects with an RL expert
def test_rl_expert_trains_resumes_and_collects_like_any_expert(suite, tmp_path, monkeypatch, capsys):
    from experts.sb3_rl import ExpertRecord, RLTrainingConfig, normalized_by, read_statistics, train_expert
    from harness import registry
    from harness.cli import main
    from harness.data.collect import expert_success, make_expert

    config = RLTrainingConfig("adroit", "door", "ppo", steps=1024, eval_every=512, eval_episodes=2,
                              hyperparameters={"n_steps": 512, "batch_size": 128, "n_epochs": 1})
    record = train_expert(suite, config, tmp_path, progress=False)
    folder = tmp_path / "adroit" / "door"
    # The record says which reward it learnt from, and its command reproduces the overrides too.
    assert record.simulator_options == {"dense_reward": "original"}
    assert record.reproduce.endswith("--eval-episodes 2 --hp batch_size=128 --hp n_epochs=1 --hp n_steps=512")
    assert [point.steps for point in record.success_curve] == [512, 1024]
    assert record.steps == 1024 and record.algorithm == "ppo"
    best = max(record.success_curve, key=lambda point: point.success)
    assert record.expert_steps == best.steps and record.success == best.success
    # Each point also has the mean return of the training episodes so far (200-step episodes).
    assert all(isinstance(point.train_return, float) for point in record.success_curve)
    assert record.hyperparameters["n_steps"] == 512 and "code_sha" in record.provenance
    # The file is the record: read back, it is the same typed record.
    assert ExpertRecord.read(folder / "expert.json") == record
    assert (folder / "learning_curve.png").stat().st_size > 0 and (folder / "expert.zip").exists()
    # Resumable: a larger step target continues from the checkpoint, another config is refused.
    longer = train_expert(suite, RLTrainingConfig(**{**config.__dict__, "steps": 1536}), tmp_path)
    assert "resumed" in capsys.readouterr().out and longer.steps == 1536
    assert [point.steps for point in longer.success_curve] == [512, 1024, 1536]
    # PPO learns on normalised observations; the statistics resume with the agent (they count every
    # training step of both segments, plus a reset at the start of each).
    assert 1536 <= read_statistics(folder / "checkpoint_normalize.npz")["obs_rms_count"] < 1536 + 5
    other = RLTrainingConfig(**{**config.__dict__, "steps": 2048, "seed": 1})
    with pytest.raises(Exception, match="under another config \\(seed\\)"):
        train_expert(suite, other, tmp_path, progress=False)
    with pytest.raises(Exception, match="has trained 1536 steps already"):  # the step target only grows
        train_expert(suite, RLTrainingConfig(**{**config.__dict__, "steps": 1024}), tmp_path, progress=False)
    # A resumed training draws new layouts, where each env stopped: 200-step episodes, so 6 layouts in
    # the first 1,024 steps (a reset, then 5 more), then a reset and 2 more in the next 512.
    state = json.loads((folder / "checkpoint.json").read_text())["state"]
    assert state["episodes_started"] == [9]
    assert longer.finished and "stable-baselines3" in longer.rl_packages
    # The expert's record is rewritten with each new best agent, so the two always describe one agent.
    assert longer.success == max(point.success for point in longer.success_curve)
    # The registered expert loads it and acts; collection measures it like a scripted one.
    monkeypatch.setenv("HARNESS_EXPERTS", str(tmp_path))
    name, expert = make_expert(suite, "adroit-rl", "door")
    state = suite.make_env("door", render=False).reset(0)
    assert expert.act(state).shape == (28,)
    # ... and acts on the state as the agent saw states when it was measured: normalised.
    from stable_baselines3 import PPO

    agent = PPO.load(folder / "expert.zip", device="cpu")
    seen = normalized_by(read_statistics(folder / "expert_normalize.npz"))(state["state"])
    np.testing.assert_allclose(expert.act(state), agent.predict(seen, deterministic=True)[0], atol=1e-6)
    assert not np.allclose(agent.predict(seen, deterministic=True)[0],
                           agent.predict(state["state"].astype(np.float32), deterministic=True)[0])
    stats = expert_success(suite, "door", attempts=2, seed=0, expert_name="adroit-rl")
    assert stats.attempts == 2
    assert json.loads((folder / "expert.json").read_text())["steps"] == 1536
    # Collection plans its attempts by the expert's measured success: this 1,536-step agent opens no door
    # on its selection layouts, so collecting with it is refused before any simulator work.
    assert longer.success == 0.0 and expert.measured_success.successes == 0
    assert main(["collect", "--suite", "adroit", "--task", "door", "--episodes", "1", "--expert", "adroit-rl",
                 "--out", str(tmp_path / "refused.zarr")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: expert 'adroit-rl' on door: the expert's measured success is 0/2: it cannot collect "
                   "demonstrations"]
    assert not (tmp_path / "refused.zarr").exists()
    assert registry.get("experts", "adroit-rl").suites == ("adroit",)
    # An expert missing the statistics it acts through is refused by name, not a traceback.
    (folder / "expert_normalize.npz").unlink()
    assert "lacks expert_normalize.npz" in registry.get("experts", "adroit-rl").unavailable("door")
    # An expert that was never trained is one clear line.
    monkeypatch.setenv("HARNESS_EXPERTS", str(tmp_path / "none"))
    assert main(["collect", "--suite", "adroit", "--task", "hammer", "--episodes", "1", "--expert", "adroit-rl",
                 "--out", str(tmp_path / "demos.zarr")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no trained RL expert for adroit/hammer" in err[0] and "harness expert train" in err[0]


@pytest.mark.parametrize("algo", ["sac", "tqc"])
def test_off_policy_experts_resume_with_their_replay_buffer(suite, algo, tmp_path):
    """SAC and TQC (the algorithms tried for Pen) train, checkpoint their replay buffer with its sha256,
    and resume with every transition so far; a replaced buffer is refused before anything loads."""
    from experts.sb3_rl import ALGORITHMS, ExpertRecord, RLTrainingConfig, train_expert

    config = RLTrainingConfig("adroit", "pen", algo, steps=300, eval_every=200, eval_episodes=1,
                              hyperparameters={"learning_starts": 100, "buffer_size": 2000, "batch_size": 32,
                                               "net_arch": [32, 32]})
    record = train_expert(suite, config, tmp_path, progress=False)
    folder = tmp_path / "adroit" / "pen"
    assert record.algorithm == algo and [point.steps for point in record.success_curve] == [200, 300]
    assert record.loaded_from == ["expert.zip"] and ExpertRecord.read(folder / "expert.json") == record
    longer = train_expert(suite, RLTrainingConfig(**{**config.__dict__, "steps": 500}), tmp_path, progress=False)
    assert [point.steps for point in longer.success_curve] == [200, 300, 400, 500]
    module, name = ALGORITHMS[algo]
    agent = getattr(__import__(module, fromlist=[name]), name).load(folder / "checkpoint.zip", device="cpu")
    agent.load_replay_buffer(folder / "replay_buffer.pkl")
    assert agent.replay_buffer.size() == 500 and agent.num_timesteps == 500
    (folder / "replay_buffer.pkl").write_bytes(b"another buffer")
    with pytest.raises(Exception, match="replay_buffer.pkl is not the file checkpoint.json records"):
        train_expert(suite, RLTrainingConfig(**{**config.__dict__, "steps": 700}), tmp_path, progress=False)


def test_hyperparameter_overrides_take_their_defaults_types():
    from experts.sb3_rl import RLTrainingConfig
    from harness.errors import HarnessError

    # YAML reads 1e-4 as a string; it is still a learning rate, 2048.0 still a step count.
    config = RLTrainingConfig("adroit", "door", "ppo", 10, hyperparameters={"learning_rate": "1e-4", "n_steps": 2048.0})
    assert config.hyperparameters == {"learning_rate": 1e-4, "n_steps": 2048}
    assert isinstance(config.hyperparameters["n_steps"], int)
    for bad, message in [({"net_arch": 256}, "list of layer widths"), ({"normalize": "yes"}, "true or false"),
                         ({"n_steps": 10.5}, "an integer"), ({"gamma": "high"}, "a number"),
                         ({"net_arch": [True]}, "list of layer widths"), ({"batch_size": 1}, "must be at least 2"),
                         ({"gamma": 5}, "must be in \\(0, 1\\]"), ({"learning_rate": -1}, "must be above 0"),
                         ({"n_epochs": 0}, "must be at least 1")]:
        with pytest.raises(HarnessError, match=message):
            RLTrainingConfig("adroit", "door", "ppo", 10, hyperparameters=bad)


def test_every_numeric_hyperparameter_has_a_valid_range():
    from experts.sb3_rl import HYPERPARAMETERS, VALID_RANGES

    numeric = {key for params in HYPERPARAMETERS.values() for key, value in params.items()
               if isinstance(value, (int, float)) and not isinstance(value, bool)}
    assert numeric == set(VALID_RANGES)


def test_an_expert_folder_is_checked_before_training(suite, tmp_path):
    """A finished expert is replaced only with --restart (which clears every file of the old one), an
    expert folder in use by another process or a file in the way is one error, before any env is built."""
    from experts.sb3_rl import RLTrainingConfig, train_expert
    from harness.locks import Lock

    folder = tmp_path / "adroit" / "door"
    folder.mkdir(parents=True)
    (folder / "expert.json").write_text(json.dumps({"algorithm": "sac", "steps": 5}))
    (folder / "replay_buffer.pkl").write_text("an earlier SAC training's")
    config = RLTrainingConfig("adroit", "door", "ppo", steps=256, eval_every=256, eval_episodes=1,
                              hyperparameters={"n_steps": 256, "batch_size": 64, "n_epochs": 1})
    with pytest.raises(Exception, match=r"holds a finished expert \(sac, 5 steps\).*pass --restart"):
        train_expert(suite, config, tmp_path, progress=False)
    (folder / "expert.json").write_text("{not json")
    with pytest.raises(Exception, match="expert.json .* is unreadable"):
        train_expert(suite, config, tmp_path, progress=False)
    lock = Lock(folder / ".lock")
    assert lock.acquire(wait=False)
    with pytest.raises(Exception, match="is in use by"):
        train_expert(suite, config, tmp_path, progress=False, restart=True)
    lock.release()
    record = train_expert(suite, config, tmp_path, progress=False, restart=True)
    assert record.algorithm == "ppo" and not (folder / "replay_buffer.pkl").exists()
    (tmp_path / "a_file").write_text("")
    with pytest.raises(Exception, match="is a file, not a folder"):
        train_expert(suite, config, tmp_path / "a_file", progress=False)


def test_dry_run_knows_the_length_of_demos_that_run_to_the_cap(tmp_path, monkeypatch, capsys):
    from harness.cli import main

    monkeypatch.delenv("HARNESS_EXPERTS", raising=False)  # the shipped Door expert
    assert main(["run", "--suite", "adroit", "--tasks", "door", "--policies", "dp", "--budget", "cpu", "--dry-run",
                 "--out", str(tmp_path / "runs"), "--data", str(tmp_path / "data")]) == 0
    out = capsys.readouterr().out
    # 30 demos x 200 steps (every Adroit episode runs to its cap) = 94 batches of 64, x 20 epochs.
    assert "1,880 steps each" in out and "guessing" not in out
    assert "\ntasks: adroit door\n" in out
    # On the shipped experts every one of the paper's Adroit tasks is planned (Relocate is not the paper's).
    assert main(["run", "--suite", "adroit", "--policies", "dp", "--budget", "cpu", "--dry-run",
                 "--out", str(tmp_path / "runs"), "--data", str(tmp_path / "data")]) == 0
    assert "\ntasks: adroit door,hammer,pen\n" in capsys.readouterr().out
    assert not (tmp_path / "runs").exists() and not (tmp_path / "data").exists()


def test_expert_success_checks_every_tasks_expert_before_measuring(tmp_path, monkeypatch, capsys):
    from harness.cli import main

    experts = tmp_path / "experts" / "adroit" / "door"
    experts.mkdir(parents=True)
    (experts / "expert.json").write_text("{not json")
    monkeypatch.setenv("HARNESS_EXPERTS", str(tmp_path / "experts"))
    assert main(["expert-success", "--suite", "adroit", "--tasks", "door,hammer", "--episodes", "1",
                 "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: no expert for door, hammer here: ") and "unreadable" in err[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("suite_name, package", [("adroit", "gymnasium_robotics"), ("robosuite", "robosuite"),
                                                  ("maniskill", "mani_skill")])
def test_a_config_naming_a_task_the_simulator_lacks_is_refused_as_the_suite_is_built(suite_name, package):
    from harness import registry
    from harness.errors import HarnessError
    from harness.suites.base import Suite, SuiteConfig

    pytest.importorskip(package)
    config = SuiteConfig.packaged(suite_name)
    groups = {**config.groups, "extra": ["juggle"]}
    with pytest.raises(HarnessError, match=f"suite {suite_name}: no .* environment.* for juggle; known: "):
        registry.get("suites", suite_name)(dataclasses.replace(config, groups=groups))

    class Unbuildable(Suite):  # neither names the env make_env builds nor builds one itself
        config_name = suite_name

        def versions(self):
            return {}

    with pytest.raises(TypeError, match="Unbuildable names no env_type"):
        Unbuildable(config)
