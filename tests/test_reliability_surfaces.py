"""Hostile input on the surfaces added after the first reliability pass (issue 35): importers, the
report's numbers, Ray, RL expert files, non-finite numbers, faults mid-run, records read from another
folder. Each is one `error:` line (or a named warning) and a non-zero exit; nothing written is lost and
nothing impossible is stored or reported."""

import json
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import write_robomimic_file

from harness.budgets import resolve
from harness.cli import main
from harness.errors import HarnessError
from harness.runs import DatasetRef, RunDir, RunIdentity, RunRecord


def cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return rc, captured.err.strip().splitlines(), captured.out


def one_error(rc, err, message):
    assert rc == 2 and len(err) == 1 and err[0].startswith("error: ") and message in err[0], (rc, err)


# --- 1. importers check their files before replaying ------------------------------------------------
def _replace(group, key, **dataset):
    del group[key]
    group.create_dataset(key, **dataset)


def _nan_at(key, step):
    def edit(file):
        values = np.zeros((3, 10 if key == "states" else 7))
        values[step, 0] = np.nan
        _replace(file["data/demo_0"], key, data=values)
    return edit


ROBOMIMIC_CASES = {
    "env_args not JSON": (lambda f: f["data"].attrs.__setitem__("env_args", "{lift"), "env_args is not JSON"),
    "no env_name": (lambda f: f["data"].attrs.__setitem__("env_args", json.dumps({"env": "Lift"})),
                    "env_args names no env_name"),
    "zero steps": (lambda f: (_replace(f["data/demo_0"], "states", data=np.zeros((0, 10))),
                              _replace(f["data/demo_0"], "actions", data=np.zeros((0, 7)))),
                   "data/demo_0/states has 0 steps"),
    "demo_x": (lambda f: f["data"].create_group("demo_x"), "data/demo_x is not named demo_<N>"),
    "no states": (lambda f: f["data/demo_0"].__delitem__("states"), "data/demo_0: no states"),
    "string actions": (lambda f: _replace(f["data/demo_0"], "actions", data=np.array([["a"] * 7] * 3, dtype="S1")),
                       "data/demo_0/actions holds |S1 values, not numbers"),
    "demo is a dataset": (lambda f: f["data"].create_dataset("demo_1", data=np.zeros(3)),
                          "data/demo_1 is an array, not a demo group"),
    "more actions than states": (lambda f: _replace(f["data/demo_0"], "actions", data=np.zeros((4, 7))),
                                 "one state before each action"),
    "NaN action": (_nan_at("actions", 2), "data/demo_0/actions: step 2 holds values that are not finite"),
    "NaN state": (_nan_at("states", 1), "data/demo_0/states: step 1 holds values that are not finite"),
    "action beyond float32": (lambda f: _replace(f["data/demo_0"], "actions", data=np.full((3, 7), 1e300)),
                              "data/demo_0/actions: step 0 holds values that are not finite"),
    "10^8 declared steps": (lambda f: _replace(f["data/demo_0"], "states", shape=(10**8, 32), chunks=(1024, 32),
                                               dtype="f8"),
                            "declares shape (100000000, 32)"),
}


@pytest.mark.parametrize("case", ROBOMIMIC_CASES)
def test_a_broken_robomimic_file_is_one_error_before_any_work(tmp_path, capsys, case):
    edit, message = ROBOMIMIC_CASES[case]
    pytest.importorskip("h5py")
    source = write_robomimic_file(tmp_path / "lift.hdf5", edit=edit)
    out = tmp_path / "out.zarr"
    started = time.perf_counter()
    rc, err, _ = cli(capsys, "import-robomimic", source, "--out", out, "--quiet")
    one_error(rc, err, message)
    assert str(source) in err[0] and not out.exists()
    assert time.perf_counter() - started < 15  # nothing replayed, nothing huge allocated


def test_a_file_that_is_not_hdf5_is_one_error(tmp_path, capsys):
    pytest.importorskip("h5py")
    source = tmp_path / "lift.hdf5"
    source.write_text("not an HDF5 file")
    (tmp_path / "lift.json").write_text(json.dumps(_maniskill_meta()))
    for command in ("import-robomimic", "import-maniskill"):
        rc, err, _ = cli(capsys, command, source, "--out", tmp_path / "out.zarr")
        one_error(rc, err, f"{source}: not a readable HDF5 file")
    assert not (tmp_path / "out.zarr").exists()


def _maniskill_meta(**episode):
    return {"env_info": {"env_id": "PickCube-v1", "env_kwargs": {"control_mode": "pd_joint_pos"}},
            "episodes": [{"episode_id": 0, "episode_seed": 5, **episode}]}


def _maniskill(path: Path, edit=None, meta=None) -> Path:
    """A ManiSkill-shaped trajectory file (3 actions, 4 states) and its metadata beside it."""
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "w") as file:
        trajectory = file.create_group("traj_0")
        trajectory.create_dataset("actions", data=np.zeros((3, 8), dtype=np.float32))
        trajectory.create_dataset("env_states/actors/cube", data=np.zeros((4, 13), dtype=np.float32))
        trajectory.create_dataset("env_states/articulations/panda", data=np.zeros((4, 31), dtype=np.float32))
        if edit is not None:
            edit(file)
    path.with_suffix(".json").write_text(json.dumps(meta if meta is not None else _maniskill_meta()))
    return path


def _nan_state(file):
    states = np.zeros((4, 13), dtype=np.float32)
    states[3, 2] = np.inf
    _replace(file["traj_0/env_states/actors"], "cube", data=states)


MANISKILL_CASES = {
    "episodes not mappings": ({"meta": {**_maniskill_meta(), "episodes": [[0, 5]]}},
                              "episodes[0] is not a mapping"),
    "no episode_id": ({"meta": {**_maniskill_meta(), "episodes": [{"episode_seed": 5}]}},
                      "episodes[0] needs an integer episode_id"),
    "no seed": ({"meta": {**_maniskill_meta(), "episodes": [{"episode_id": 0}]}},
                "needs an integer episode_id and episode_seed (or reset_kwargs.seed)"),
    "seed of the wrong type": ({"meta": _maniskill_meta(episode_seed="five")}, "got 0 and 'five'"),
    "env_kwargs not a mapping": ({"meta": {**_maniskill_meta(), "env_info": {"env_id": "PickCube-v1",
                                                                              "env_kwargs": [1]}}},
                                 "env_info.env_kwargs is not a mapping"),
    "no env_states": ({"edit": lambda f: f["traj_0"].__delitem__("env_states")}, "traj_0: no env_states"),
    "fewer states than actions": ({"edit": lambda f: _replace(f["traj_0/env_states/actors"], "cube",
                                                              data=np.zeros((2, 13)))},
                                  "env_states/actors/cube has 2 steps; at least 3 needed"),
    "string actions": ({"edit": lambda f: _replace(f["traj_0"], "actions", data=np.array([["x"] * 8] * 3, "S1"))},
                       "traj_0/actions holds |S1 values, not numbers"),
    "NaN action": ({"edit": lambda f: _replace(f["traj_0"], "actions", data=np.full((3, 8), np.nan))},
                   "traj_0/actions: step 0 holds values that are not finite"),
    "infinite state": ({"edit": _nan_state}, "env_states/actors/cube: step 3 holds values that are not finite"),
    "a trajectory that is an array": ({"edit": lambda f: (f.__delitem__("traj_0"),
                                                          f.create_dataset("traj_0", data=np.zeros(3)))},
                                      "traj_0 is an array, not a group"),
}


@pytest.mark.parametrize("case", MANISKILL_CASES)
def test_a_broken_maniskill_file_is_one_error_before_any_work(tmp_path, capsys, case):
    pytest.importorskip("mani_skill")
    spec, message = MANISKILL_CASES[case]
    source = _maniskill(tmp_path / "pick.h5", spec.get("edit"), spec.get("meta"))
    out = tmp_path / "out.zarr"
    rc, err, _ = cli(capsys, "import-maniskill", source, "--out", out, "--quiet")
    one_error(rc, err, message)
    assert not out.exists()


# --- 2. the report skips a record whose numbers are impossible ---------------------------------------
def _finished_record(tmp_path, seed=0, **numbers) -> RunDir:
    from harness.suites.base import SuiteConfig

    config = resolve("smoke", "metaworld", "dp")
    identity = RunIdentity("smoke", "button-press-topdown", "dp", "smoke", seed)
    record = RunRecord(identity=identity, group="easy", config=config, config_hash=config.hash(),
                       dataset=DatasetRef("d.zarr", "0" * 64, 1, 1), suite_config=SuiteConfig.packaged(
                           "smoke"), simulator_versions={}, code_sha="x", python="3",
                       platform="p", packages={}, started="2025-01-01T00:00:00+00:00", status="complete",
                       top_k=1, success_top_k=0.5, success_final=0.5)
    for key, value in numbers.items():
        setattr(record, key, value)
    run_dir = RunDir.of(tmp_path / "runs", identity)
    run_dir.write_record(record)
    return run_dir


@pytest.mark.parametrize("value", [float("nan"), -0.075, 7.5, float("inf")])
def test_a_record_with_an_impossible_success_rate_is_skipped_by_name(tmp_path, capsys, value):
    good = _finished_record(tmp_path, seed=0)
    bad = _finished_record(tmp_path, seed=1, success_top_k=value)
    rc, err, out = cli(capsys, "report", "--runs", tmp_path / "runs", "--out", tmp_path / "report",
                       "--table", "summary")
    assert rc == 0, err
    assert f"warning: skipping {bad.record_path}" in out
    assert str(good.record_path) not in out
    long = (tmp_path / "report" / "results_long.csv").read_text()
    assert "50.0" in long and "750" not in long and "nan" not in long.lower().replace("n_seeds", "")


def test_a_run_json_that_is_a_folder_is_a_named_record_not_a_traceback(tmp_path, capsys):
    good = _finished_record(tmp_path, seed=0)
    folder = RunDir.of(tmp_path / "runs", RunIdentity("smoke", "button-press-topdown", "dp", "smoke", 1))
    folder.record_path.mkdir(parents=True)
    rc, err, out = cli(capsys, "report", "--runs", tmp_path / "runs", "--out", tmp_path / "report",
                       "--table", "summary")
    assert rc == 0 and f"warning: skipping {folder.record_path} is not a readable run record" in out, (err, out)
    rc, err, _ = cli(capsys, "eval", "--run", folder.path)
    one_error(rc, err, "is not a readable run record (IsADirectoryError)")
    assert good.record_path.exists()


# --- 5. numbers must be finite and in range; YAML is bounded --------------------------------------
@pytest.mark.parametrize("value", ["nan", "inf", "-1"])
def test_temporal_ensemble_must_be_a_finite_non_negative_number(tmp_path, capsys, value):
    rc, err, _ = cli(capsys, "eval", "--run", tmp_path / "no-run", "--temporal-ensemble", value)
    one_error(rc, err, f"--temporal-ensemble: must be a finite number of at least 0, got {value}")


BUDGET = Path(__file__).resolve().parent.parent / "harness" / "configs" / "budgets" / "smoke.yaml"


@pytest.mark.parametrize("edit, message", [
    (("    lr: 3.0e-4", "    lr: .inf"), "train: lr should be a finite number, got inf"),
    (("    lr: 3.0e-4", "    lr: .nan"), "train: lr should be a finite number, got nan"),
    (("    weight_decay: 1.0e-6", "    weight_decay: -1.0"), "weight_decay must be a finite number of at least 0"),
    (("    betas: [0.95, 0.999]", "    betas: [0.9, 1.5]"), "betas must each be in [0, 1)"),
    (("    lr: 3.0e-4", "    lr: 3.0e-4\n    ema_power: -.inf"), "ema_power should be a finite number, got -inf"),
    (("description: ", "description: {a: 1}\nwas: "), "description should be text, got dict"),
])
def test_non_finite_or_out_of_range_budget_floats_name_the_key(tmp_path, capsys, monkeypatch, edit, message):
    text = BUDGET.read_text()
    assert edit[0] in text
    budget = tmp_path / "budget.yaml"
    budget.write_text(text.replace(*edit, 1).replace("\nwas: ", "\n# was: "))
    monkeypatch.chdir(tmp_path)
    rc, err, _ = cli(capsys, "run", "--suite", "smoke", "--budget", budget, "--dry-run")
    one_error(rc, err, message)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["budget.yaml"]


BOMB = "[" + ", ".join(["&a0 [x, x, x, x, x, x, x, x, x]"] + [
    f"&a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 9)]) + ", *a8]"


@pytest.mark.parametrize("argv", [
    ["run", "--suite", "smoke", "--policies", "dp", "--dry-run", "--option", f"dp.down_dims={BOMB}"],
    ["expert", "train", "--suite", "adroit", "--task", "door", "--steps", "10", "--hp", f"net_arch={BOMB}"],
])
def test_a_yaml_alias_bomb_in_an_option_is_refused_at_once(tmp_path, capsys, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    started = time.perf_counter()
    rc, err, _ = cli(capsys, *argv)
    one_error(rc, err, "expands to more than 100,000 values")
    assert time.perf_counter() - started < 15 and list(tmp_path.iterdir()) == []


def test_a_yaml_alias_bomb_in_a_budget_is_refused_at_once(tmp_path, capsys, monkeypatch):
    budget = tmp_path / "budget.yaml"
    budget.write_text(BUDGET.read_text().replace("  policies:\n", f"  policies:\n    dp: {{down_dims: {BOMB}}}\n"
                                                 "  was_policies:\n", 1))
    monkeypatch.chdir(tmp_path)
    started = time.perf_counter()
    rc, err, _ = cli(capsys, "run", "--suite", "smoke", "--policies", "dp", "--budget", budget, "--dry-run")
    one_error(rc, err, f"{budget}: the YAML expands to more than 100,000 values")
    assert time.perf_counter() - started < 15


def test_load_yaml_refuses_a_document_that_contains_itself():
    from harness.schema import load_yaml

    with pytest.raises(HarnessError, match="contain itself"):
        load_yaml("&a [1, *a]", "x")
    assert load_yaml("a: &b [1, 2]\nc: *b", "x") == {"a": [1, 2], "c": [1, 2]}  # a small alias is fine


# --- 7. a record finds its dataset from any folder -------------------------------------------------
def test_a_record_finds_its_dataset_wherever_the_command_starts(tmp_path, monkeypatch):
    from helpers import write_random_store

    from harness.runs import dataset_location, stored_dataset_path

    project = tmp_path / "project"
    store = write_random_store(project / "data" / "smoke" / "t" / "d.zarr", (8, 8), episodes=1, length=3).path
    run_dir = RunDir.of(project / "runs", RunIdentity("smoke", "t", "dp", "smoke", 0))
    monkeypatch.chdir(project)
    stored = stored_dataset_path(run_dir, Path("data/smoke/t/d.zarr"))
    assert stored == "../data/smoke/t/d.zarr"  # relative to the results root: names no folder of this machine
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    for path in (stored, "data/smoke/t/d.zarr"):  # today's records, and those relative to where `run` started
        assert dataset_location(run_dir, DatasetRef(path, "0" * 64, 1, 3)).resolve() == store.resolve()
    with pytest.raises(HarnessError) as caught:
        dataset_location(run_dir, DatasetRef("data/smoke/t/gone.zarr", "0" * 64, 1, 3))
    message = str(caught.value)
    assert "its dataset data/smoke/t/gone.zarr is not found; tried" in message
    assert str(project / "data" / "smoke" / "t" / "gone.zarr") in message
    assert str(elsewhere / "data" / "smoke" / "t" / "gone.zarr") in message


def test_eval_of_a_run_started_elsewhere_finds_its_dataset(tmp_path, capsys, monkeypatch):
    """`harness eval --run` from another folder gets past the dataset (to the weights, garbage here)."""
    pytest.importorskip("torch")
    from helpers import write_random_store

    project = tmp_path / "project"
    config = resolve("smoke", "metaworld", "dp")
    write_random_store(project / "data" / "d.zarr", config.image_size, episodes=1)
    run_dir = _finished_record(project, dataset=DatasetRef("data/d.zarr", "0" * 64, 1, 12))
    run_dir.weights.parent.mkdir(parents=True)
    run_dir.weights.write_bytes(b"garbage")
    monkeypatch.chdir(tmp_path)
    rc, err, _ = cli(capsys, "eval", "--run", run_dir.path.relative_to(tmp_path), "--episodes", "1")
    one_error(rc, err, f"{run_dir.weights.relative_to(tmp_path)} cannot be loaded")
    assert sorted(p.name for p in run_dir.path.iterdir()) == ["checkpoints", "run.json"]


# --- 6. faults mid-run: a full disk, a folder that takes no file ----------------------------------
# A full disk, for real: the file size limit (RLIMIT_FSIZE, with SIGXFSZ ignored) makes every write past
# it fail with EFBIG, in this process and in the ffmpeg it starts, as a write to a full disk fails.
FULL_DISK = """
import resource, signal
def full_disk(limit=1024):
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.RLIM_INFINITY))
"""


def _python(code: str, *args, cwd=None):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-c", FULL_DISK + code, *map(str, args)], capture_output=True, text=True,
                          timeout=600, cwd=cwd or Path(__file__).resolve().parent.parent)


def test_a_video_cut_short_by_a_full_disk_is_one_error_and_no_partial_file(tmp_path):
    result = _python("""
import sys
from pathlib import Path
import numpy as np
from harness.errors import HarnessError
from harness.evaluate.evaluator import write_video
full_disk(20_000)
try:
    write_video(Path(sys.argv[1]) / "seed_0_fail.mp4", np.random.default_rng(0).integers(0, 255, (40, 64, 64, 3),
                                                                                      dtype=np.uint8))
except HarnessError as exc:
    print(f"HarnessError: {exc}")
""", tmp_path)
    assert result.stdout.strip() == (f"HarnessError: video {tmp_path / 'seed_0_fail.mp4'} cannot be written (ffmpeg "
                                     "cannot read it back: it was cut short (a full disk?))"), result
    assert result.stderr == "" and list(tmp_path.iterdir()) == []  # ffmpeg silent, no partial .mp4, no temp


def test_a_video_into_a_folder_that_cannot_be_one_is_one_error(tmp_path):
    from harness.evaluate.evaluator import write_video

    (tmp_path / "videos").write_text("a file")
    with pytest.raises(HarnessError, match=r"video .*videos/v.mp4 cannot be written \(\[Errno 17\] File exists"):
        write_video(tmp_path / "videos" / "v.mp4", np.zeros((3, 16, 16, 3), np.uint8))
    assert (tmp_path / "videos").read_text() == "a file"


def test_tensorboard_on_a_full_disk_is_one_error_without_its_threads_traceback(tmp_path):
    pytest.importorskip("tensorboard")
    result = _python("""
import sys
from harness.runs import RunDir
from harness.train.loggers import open_logger
logger = open_logger("tensorboard", RunDir(sys.argv[1]), "r", {})
full_disk(100)
try:
    for step in range(2000):
        logger.log({"loss": 1.0, "lr": 0.1}, step)
    logger.close()
except Exception as exc:
    print(f"{type(exc).__name__}: {exc}")
""", tmp_path)
    assert result.stdout.strip() == (f"HarnessError: --logger tensorboard: cannot write to {tmp_path / 'tensorboard'} "
                                     "([Errno 27] File too large)"), result
    assert "Traceback" not in result.stderr, result.stderr


@pytest.fixture
def unwritable_folder(tmp_path):
    """A folder no file can be created in: immutable for root (chattr +i), read-only for anyone else."""
    import os
    import subprocess

    folder = tmp_path / "locked"
    folder.mkdir()
    as_root = os.geteuid() == 0
    if as_root:
        if subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode != 0:
            pytest.skip("root, and chattr +i is not available here to make a folder unwritable")
    else:
        folder.chmod(0o555)
    try:
        yield folder
    finally:
        subprocess.run(["chattr", "-i", str(folder)], capture_output=True) if as_root else folder.chmod(0o755)


def test_tensorboard_into_a_folder_that_takes_no_file_is_one_error_up_front(unwritable_folder):
    pytest.importorskip("tensorboard")
    from harness.train.loggers import open_logger

    with pytest.raises(HarnessError, match=f"--logger tensorboard: {unwritable_folder} takes no file"):
        open_logger("tensorboard", type("RunDirOf", (), {"tensorboard": unwritable_folder})(), "r", {})
    assert list(unwritable_folder.iterdir()) == []


def test_a_video_into_a_folder_that_takes_no_file_is_one_error(unwritable_folder):
    from harness.evaluate.evaluator import write_video

    with pytest.raises(HarnessError, match=f"video {unwritable_folder / 'v.mp4'} cannot be written"):
        write_video(unwritable_folder / "v.mp4", np.zeros((3, 16, 16, 3), np.uint8))
    assert list(unwritable_folder.iterdir()) == []


TINY = {"    epochs: 10 ": "    epochs: 1 ", "    eval_untrained: true": "    eval_untrained: false",
        "    episodes: 2": "    episodes: 1", "    max_episode_steps: 30": "    max_episode_steps: 5",
        "    videos: 1": "    videos: 0"}


@pytest.mark.sim
@pytest.mark.slow  # trains until the disk fills, then resumes
def test_a_disk_that_fills_during_training_is_one_error_and_the_next_run_resumes(tmp_path):
    """The record stays as last written (`running`, whole), no temp is left, and the next run resumes it."""
    pytest.importorskip("metaworld")
    from helpers import write_random_store

    from harness.jobs.runner import demo_path

    text = BUDGET.read_text()
    for old, new in TINY.items():
        assert old in text
        text = text.replace(old, new)
    budget = tmp_path / "tiny.yaml"
    budget.write_text(text)
    config = resolve(str(budget), "smoke", "dp")
    write_random_store(demo_path(tmp_path / "data", type("Named", (), {"name": "smoke"}), "button-press-topdown",
                                 config), config.image_size)
    argv = ["train", "--suite", "smoke", "--task", "button-press-topdown", "--policy", "dp", "--budget", budget,
            "--out", tmp_path / "runs", "--data", tmp_path / "data", "--quiet", "--device", "cpu"]
    result = _python("""
import sys
from harness.cli import main
from harness.train import trainer
fit = trainer.Trainer.fit
def fit_on_a_full_disk(self):  # the disk fills as training starts: the record is written, nothing after it
    full_disk()
    return fit(self)
trainer.Trainer.fit = fit_on_a_full_disk
sys.exit(main(sys.argv[1:]))
""", *argv)
    run_dir = RunDir.of(tmp_path / "runs", RunIdentity("smoke", "button-press-topdown", "dp", "smoke", 0))
    err = [line for line in result.stderr.splitlines() if "Warning" not in line and line.strip()
           and not line.startswith("  ")]  # torch's UserWarnings aside
    assert result.returncode == 2 and len(err) == 1, result.stderr
    assert err[0].startswith(f"error: run {run_dir.path} failed (") and "File too large" in err[0], err
    assert err[0].endswith("; its record could not be updated (File too large): the next run of it resumes it as "
                           "interrupted"), err
    assert "Traceback" not in result.stderr
    assert json.loads(run_dir.record_path.read_text())["status"] == "running"
    assert [p.name for p in run_dir.path.rglob("*") if ".tmp" in p.name] == []
    resumed = _python("import sys\nfrom harness.cli import main\nsys.exit(main(sys.argv[1:]))", *argv)
    assert resumed.returncode == 0, resumed.stderr
    assert "it was interrupted (status 'running', no live process holds it)" in resumed.stdout
    assert json.loads(run_dir.record_path.read_text())["status"] == "complete"


# --- 4. RL expert files: hashed, no pickle, finite hyper-parameters --------------------------------
@pytest.mark.parametrize("value", [".inf", "inf", ".nan", "-.inf"])
def test_a_non_finite_learning_rate_is_one_error(tmp_path, capsys, value):
    pytest.importorskip("stable_baselines3")
    rc, err, _ = cli(capsys, "expert", "train", "--suite", "adroit", "--task", "door", "--steps", "10",
                     "--hp", f"learning_rate={value}", "--out", tmp_path / "experts")
    one_error(rc, err, "hyper-parameter learning_rate: must be a finite number")
    assert list(tmp_path.iterdir()) == []


PICKLE_THAT_RUNS_CODE = b"cos\nsystem\n(S'touch {marker}'\ntR."


@pytest.mark.sim
def test_rl_expert_files_are_checked_against_their_record_before_loading(tmp_path, capsys, monkeypatch):
    """A PPO expert whose step target is not a multiple of its rollout: its own reproduce command goes on
    in its folder; a truncated or garbage checkpoint or statistics file, a replaced agent and an old
    pickled statistics file are each one error, and nothing is unpickled."""
    pytest.importorskip("gymnasium_robotics")
    pytest.importorskip("stable_baselines3")
    import shlex

    from harness import registry

    root = tmp_path / "experts"
    rc, err, _ = cli(capsys, "expert", "train", "--suite", "adroit", "--task", "door", "--steps", "600",
                     "--eval-every", "512", "--eval-episodes", "1", "--hp", "n_steps=512", "--hp", "batch_size=128",
                     "--hp", "n_epochs=1", "--out", root, "--quiet")
    assert rc == 0, err
    folder = root / "adroit" / "door"
    record = json.loads((folder / "expert.json").read_text())
    assert record["steps"] == 1024 and sorted(record["files"]) == ["expert.zip", "expert_normalize.npz"]
    assert not list(folder.glob("*normalize.pkl"))
    rc, err, out = cli(capsys, *shlex.split(record["reproduce"])[1:], "--out", root, "--quiet")
    assert rc == 0 and "after 1024 steps" in out, err  # nothing left to train: the expert is as it was
    monkeypatch.setenv("HARNESS_EXPERTS", str(root))
    expert = registry.get("experts", "adroit-rl")
    assert expert.unavailable("door") is None
    expert("door")  # loads

    def broken(name, content, message):
        original = (folder / name).read_bytes()
        (folder / name).write_bytes(content(original))
        try:
            rc, err, _ = cli(capsys, "expert", "train", "--suite", "adroit", "--task", "door", "--steps", "2048",
                             "--eval-every", "512", "--eval-episodes", "1", "--hp", "n_steps=512", "--hp",
                             "batch_size=128", "--hp", "n_epochs=1", "--out", root, "--quiet")
            one_error(rc, err, message)
        finally:
            (folder / name).write_bytes(original)

    for name in ("checkpoint.zip", "checkpoint_normalize.npz"):
        broken(name, lambda data: data[: len(data) // 2], f"{folder / name} is not the file checkpoint.json records")
        broken(name, lambda data: b"garbage", f"{folder / name} is not the file checkpoint.json records")
    (folder / "expert.zip").write_bytes((folder / "checkpoint.zip").read_bytes()[:100])
    with pytest.raises(HarnessError, match="expert.zip is not the file expert.json records .*its sha256 differs"):
        expert("door")
    # An expert of an older harness: its statistics a pickle that would run code; it is never opened.
    marker = tmp_path / "ran"
    (folder / "expert_normalize.npz").unlink()
    (folder / "expert_normalize.pkl").write_bytes(PICKLE_THAT_RUNS_CODE.replace(b"{marker}", str(marker).encode()))
    assert "a pickle of an older harness, can run code when loaded" in expert.unavailable("door")
    with pytest.raises(HarnessError, match="lacks expert_normalize.npz"):
        expert("door")
    assert not marker.exists()


# --- 3. Ray: an unreachable cluster, an infeasible job, SIGTERM (a real local Ray) ---------------
def _harness(*argv, cwd=None):
    import os
    import subprocess
    import sys

    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(Path(__file__).resolve().parent.parent)}
    return subprocess.Popen([sys.executable, "-m", "harness.cli", *map(str, argv)], env=env, cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_an_unreachable_ray_address_is_one_error_in_seconds(tmp_path):
    pytest.importorskip("ray")
    import socket

    with socket.socket() as probe:  # a port nothing listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    proc = _harness("run", "--suite", "smoke", "--policies", "dp", "--budget", "smoke", "--backend", "ray",
                    "--address", f"127.0.0.1:{port}", "--out", tmp_path / "runs", "--data", tmp_path / "data",
                    "--quiet")
    out, err = proc.communicate(timeout=120)  # Ray's own retries would outlast it; the message is our 10-s probe's
    assert proc.returncode == 2 and err.strip().splitlines() == [
        f"error: cannot reach the Ray cluster at 127.0.0.1:{port} (Connection refused within 10 s)"], err


@pytest.mark.slow  # starts a local Ray
def test_a_job_larger_than_the_local_ray_is_one_error_not_a_wait(tmp_path):
    pytest.importorskip("ray")
    budget = tmp_path / "big.yaml"
    budget.write_text(BUDGET.read_text().replace("  train: {cpus: 1}", "  train: {cpus: 64}"))
    proc = _harness("run", "--suite", "smoke", "--policies", "dp", "--budget", budget, "--backend", "ray",
                    "--ray-cpus", "1", "--out", tmp_path / "runs", "--data", tmp_path / "data", "--quiet")
    out, err = proc.communicate(timeout=180)  # a job waiting for 64 CPUs would wait past it
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert proc.returncode == 2 and lines[-1] == ("error: the budget's resources.train asks 64 CPUs per job; this Ray "
                                                  "has 1 (--ray-cpus, or the budget's resources block)"), err
    assert [line for line in lines if line.startswith("error:")] == lines[-1:]
    assert not list((tmp_path / "data").rglob("*.zarr")) and not list((tmp_path / "runs").rglob("run.json"))


@pytest.mark.sim
@pytest.mark.slow  # a grid on a local Ray, stopped mid-training
def test_sigterm_under_ray_is_the_harness_stop_and_no_record_stays_running(tmp_path):
    pytest.importorskip("ray")
    pytest.importorskip("metaworld")
    import signal

    from helpers import write_random_store

    from harness.jobs.runner import demo_path, held_out_config

    config = resolve("smoke", "smoke", "dp")
    for demos in (config, held_out_config(config)):  # demos and the vision probe's ready: the job trains at once
        write_random_store(demo_path(tmp_path / "data", type("Named", (), {"name": "smoke"}), "button-press-topdown",
                                     demos), config.image_size)
    proc = _harness("run", "--suite", "smoke", "--policies", "dp", "--budget", "smoke", "--backend", "ray",
                    "--ray-cpus", "1", "--out", tmp_path / "runs", "--data", tmp_path / "data", "--quiet")
    run_dir = RunDir.of(tmp_path / "runs", RunIdentity("smoke", "button-press-topdown", "dp", "smoke", 0))
    try:
        deadline = time.time() + 240  # Ray's start and the first evaluation, on a loaded 2-core machine too
        while not (run_dir.eval_log.exists() and proc.poll() is None):  # training, past its first evaluation
            assert time.time() < deadline and proc.poll() is None, proc.communicate()
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == "error: terminated (SIGTERM)", err
    assert "Aborted" not in err and "*** SIGTERM" not in err and "Traceback" not in err, err
    record = json.loads(run_dir.record_path.read_text())
    assert record["status"] == "interrupted" and record["error"] == "Terminated: stopped by SIGTERM", record
