"""Hostile input and interrupted or concurrent work: one `error:` line before any work, nothing
written is lost, a run resumes only under its own config, stores are verified, runs are locked."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import write_random_store

from harness.atomic import HOST, remove_stale_temps, write_text_atomic
from harness.budgets import resolve
from harness.cli import Terminated, main
from harness.data.demo_store import DemoDataset, DemoWriter, check_output_dir
from harness.errors import HarnessError
from harness.jobs.runner import _prepare_run_dir, demo_path, ensure_demos, run_one
from harness.locks import Lock
from harness.runs import DatasetRef, RunDir, RunIdentity, RunRecord
from harness.suites.base import SuiteConfig

BUDGET = Path(__file__).resolve().parent.parent / "harness" / "configs" / "budgets" / "smoke.yaml"


def cli(capsys, *argv):
    rc = main(list(argv))
    captured = capsys.readouterr()
    return rc, captured.err.strip().splitlines()


def dead_pid() -> int:
    """A pid no process has: the kernel hands out pids below pid_max (a reaped child's pid would do,
    until a busy machine gives it to a new process)."""
    return int(Path("/proc/sys/kernel/pid_max").read_text())


# --- 3. numbers and budget values, checked before any work ------------------------------------
@pytest.mark.parametrize("argv, message", [
    (["run", "--suite", "smoke", "--seeds", "1000000000"], "--seeds: must be in [1, 100]"),
    (["run", "--suite", "smoke", "--seeds", "99999999999999999999"], "--seeds: must be in [1, 100]"),
    (["run", "--suite", "smoke", "--first-seed", "-5"], "--first-seed: must be in [0, 9999]"),
    (["run", "--suite", "smoke", "--first-seed", "9999", "--seeds", "2"], "reaches seed 10000"),
    (["run", "--suite", "smoke", "--policies", ","], "names no policy"),
    (["eval", "--run", "x", "--episodes", "0"], "--episodes: must be in [1, 100000], got 0"),
    (["eval", "--run", "x", "--episodes", "-2"], "--episodes: must be in [1, 100000], got -2"),
    (["eval", "--run", "x", "--batch", "0"], "--batch: must be in [1, 256], got 0"),
    (["eval", "--run", "x", "--async", "--batch", "4"], "--batch runs episodes in lockstep, which needs synchronous"),
    (["collect", "--suite", "smoke", "--task", "reach", "--episodes", "abc", "--out", "x"], "expected an integer"),
    (["run", "--suite", "smoke", "--option", "dp.feature_dim=abc"], "feature_dim should be int, got str 'abc'"),
    (["run", "--suite", "smoke", "--policies", "dp", "--option", "h3dp.num_layers=2"],
     "--option names h3dp, which is not among the policies run (dp)"),
])
def test_bad_numbers_are_one_error_line_before_any_work(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    rc, err = cli(capsys, *argv)
    assert rc == 2 and len(err) == 1 and err[0].startswith("error: ") and message in err[0], err
    assert list(tmp_path.iterdir()) == []  # no runs/, no data/


def test_the_latency_benchmark_refuses_an_option_of_no_policy_it_measures():
    bench = Path(__file__).resolve().parent.parent / "bench"
    proc = subprocess.run([sys.executable, str(bench / "policy_latency.py"), "--policies", "dp", "--option",
                           "h3dp.num_layers=2"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stdout == "", proc.stdout
    assert proc.stderr.strip().splitlines() == ["error: --option names h3dp, which is not among the policies run (dp)"]


@pytest.mark.parametrize("edit, message", [
    (("    episodes: 2", "    episodes: 0"), "eval: episodes must be at least 1, got 0"),
    (("    episodes: 2", "    episodes: 2\n    batch: 0"), "eval: batch must be at least 1, got 0"),
    (("    epochs: 10 ", "    epochs: -2 "), "train: epochs must be at least 1, got -2"),
    (("    epochs: 10 ", "    epochs: ten "), "train: epochs should be int, got str 'ten'"),
    (("    lr: 3.0e-4", "    lr: 1e-4"), "train: lr should be float, got str '1e-4'"),  # YAML 1.1 reads 1e-4 as text
    (("name: smoke", "name: ../../../../escaped"), "cannot name a folder"),
    (("suites: {}", "suites: x"), "suites must be a mapping, got str 'x'"),
    (("  policies:\n", "  policies: x\n  was_policies:\n"), "policies must be a mapping, got str 'x'"),
    (("  policy_train:\n", "  policy_train: x\n  was_policy_train:\n"), "policy_train must be a mapping"),
    (("  policy_diffusion:\n", "  policy_diffusion: x\n  was_policy_diffusion:\n"), "policy_diffusion must be a"),
    (("{obs: 2,", "{obs: two,"), "horizons.obs should be int, got str 'two'"),
    (("defaults:\n", "defaults: null\nwas_defaults:\n"), "unknown top-level key(s) was_defaults"),
])
def test_bad_budget_values_name_the_key_and_the_file(tmp_path, capsys, monkeypatch, edit, message):
    budget = tmp_path / "budget.yaml"
    assert edit[0] in BUDGET.read_text()
    budget.write_text(BUDGET.read_text().replace(*edit))
    monkeypatch.chdir(tmp_path)
    rc, err = cli(capsys, "run", "--suite", "smoke", "--budget", str(budget))
    assert rc == 2 and len(err) == 1 and message in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["budget.yaml"]


@pytest.mark.parametrize("suite, edit, message", [
    ("metaworld", lambda o: {"dense_reward": "original"},
     "suite metaworld: simulator_options: unknown key(s) dense_reward; it takes none"),
    ("robosuite", lambda o: {**o, "control_frequency": 10}, "unknown key(s) control_frequency; known: robot,"),
    ("robosuite", lambda o: {k: v for k, v in o.items() if k != "robot"}, "simulator_options: missing key(s) robot"),
    ("robosuite", lambda o: {**o, "control_freq": "fast"}, "control_freq should be int, got str 'fast'"),
    ("adroit", lambda o: {"dense_rewards": "installed"}, "unknown key(s) dense_rewards; known: dense_reward"),
    ("maniskill", lambda o: {**o, "tasks": {**o["tasks"], "PickCube": {**o["tasks"]["PickCube"], "max_steps": 50}}},
     "suite maniskill: simulator_options.tasks.PickCube: unknown key(s) max_steps; known: env_id, max_episode_steps"),
])
def test_a_misspelled_simulator_option_is_one_error_not_a_silent_default(suite, edit, message):
    from harness import registry

    config = SuiteConfig.packaged(suite)
    with pytest.raises(HarnessError) as caught:
        registry.get("suites", suite)(dataclasses.replace(config, simulator_options=edit(config.simulator_options)))
    assert message in str(caught.value)
    registry.get("suites", suite)(config)  # the packaged options pass


def test_non_utf8_budget_and_unusable_output_folders(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bin.yaml").write_bytes(b"name: x\xff\xfe\n")
    assert cli(capsys, "run", "--suite", "smoke", "--budget", "bin.yaml")[1] == [
        "error: budget file bin.yaml is not UTF-8 text"]
    (tmp_path / "a_file").write_text("keep")
    rc, err = cli(capsys, "report", "--runs", "runs", "--out", "a_file")
    assert rc == 2 and err == ["error: --out a_file is a file, not a folder"]
    rc, err = cli(capsys, "run", "--suite", "smoke", "--data", "a_file/sub")
    assert rc == 2 and len(err) == 1 and "--data a_file/sub cannot be created" in err[0]
    assert (tmp_path / "a_file").read_text() == "keep"


def test_run_names_cannot_escape_the_results_root():
    with pytest.raises(HarnessError, match="cannot name a folder"):
        RunIdentity("metaworld", "reach", "../../etc", "smoke", 0)
    with pytest.raises(HarnessError, match="non-negative"):
        RunIdentity("metaworld", "reach", "dp", "smoke", -1)


# --- 1. resume only under the same config --------------------------------------------------------
def _record(config, identity, dataset_path) -> RunRecord:
    return RunRecord(identity=identity, group="easy", config=config, config_hash=config.hash(),
                     dataset=DatasetRef(str(dataset_path), "0" * 64, 1, 1), suite_config=SuiteConfig.packaged("smoke"),
                     simulator_versions={}, code_sha="x", python="3", platform="p", packages={}, started="t")


def test_resume_under_another_config_names_the_difference_and_restart_starts_afresh(tmp_path, capsys):
    config = resolve("smoke", "metaworld", "dp")
    identity = RunIdentity("smoke", "button-press-topdown", "dp", "smoke", 0)
    run_dir = RunDir.of(tmp_path, identity)
    run_dir.write_record(_record(config, identity, tmp_path / "d.zarr"))
    run_dir.checkpoint.parent.mkdir(parents=True)
    run_dir.checkpoint.write_bytes(b"checkpoint of the old config")
    changed = dataclasses.replace(config, train=dataclasses.replace(config.train, lr=1e-4),
                                  policy_options={**config.policy_options, "down_dims": [16, 32]})
    with pytest.raises(HarnessError, match=r"another config \(policy_options\.down_dims: \[32, 64\] -> \[16, 32\]; "
                                           r"train\.lr: 0\.0003 -> 0\.0001\); re-run with --restart"):
        _prepare_run_dir(run_dir, changed, restart=False)
    assert run_dir.checkpoint.exists()  # nothing touched
    run_dir.checkpoint.rename(run_dir.checkpoint.with_name("aside.pt"))
    assert _prepare_run_dir(run_dir, changed, restart=False) is None  # nothing trained yet: a fresh start
    run_dir.checkpoint.with_name("aside.pt").rename(run_dir.checkpoint)
    assert _prepare_run_dir(run_dir, config, restart=False).config_hash == config.hash()
    assert "from its checkpoint: it was interrupted (status 'running'" in capsys.readouterr().out  # no live holder
    run_dir.checkpoint.rename(run_dir.checkpoint.with_name("aside.pt"))
    assert _prepare_run_dir(run_dir, config, restart=False) is not None  # its record, with no weights to load
    assert "afresh (it stopped before its first checkpoint)" in capsys.readouterr().out
    run_dir.checkpoint.with_name("aside.pt").rename(run_dir.checkpoint)
    assert _prepare_run_dir(run_dir, changed, restart=True) is None
    assert not run_dir.checkpoint.exists() and not run_dir.record_path.exists()


def test_the_dry_run_tells_each_job_as_the_runner_would_find_it(tmp_path):
    from harness.jobs.grid import TrainJob, job_state
    from harness.jobs.plan import select_suites

    config = resolve("smoke", "metaworld", "dp")
    job = TrainJob(select_suites("smoke")[0][0], "button-press-topdown", config, 0)
    run_dir = RunDir.of(tmp_path, job.identity)
    holder = Lock(run_dir.lock)
    assert holder.acquire(wait=False)  # a run collecting its demos holds its lock before it has a record
    try:
        assert job_state(job, tmp_path).kind == "running" and job_state(job, tmp_path).progress == "no checkpoint yet"
    finally:
        holder.release()
    assert job_state(job, tmp_path).kind == "new"
    run_dir.write_record(_record(config, identity=job.identity, dataset_path=tmp_path / "d.zarr"))
    assert job_state(job, tmp_path).kind == "new"  # status running, no live holder, no checkpoint: afresh
    run_dir.checkpoint.parent.mkdir(parents=True)
    run_dir.checkpoint.write_bytes(b"a checkpoint")
    epochs = config.train.epochs
    for last, left in ((epochs // 2, 1 - (epochs // 2) / epochs), (epochs + 5, 0.0)):  # the latter: an old log
        run_dir.train_log.write_text(json.dumps({"epoch": last, "step": 1, "phase": "main", "lr": 0.1,
                                                 "seconds": 1.0, "cpu_seconds": 1.0, "loss": 0.5}) + "\n")
        state = job_state(job, tmp_path)
        assert (state.kind, state.epoch, state.left) == ("resume", last, pytest.approx(left))
    assert state.progress == f"checkpointed at epoch {epochs + 5} of {epochs}"
    run_dir.train_log.write_text('{"epoch": 3, "pha')  # cut short: the run trusts its checkpoint, and so does the plan
    state = job_state(job, tmp_path)
    assert (state.kind, state.epoch, state.left) == ("resume", None, 1.0) and "epoch unknown" in state.progress
    other = dataclasses.replace(job, config=dataclasses.replace(config, train=dataclasses.replace(config.train,
                                                                                                   lr=1e-4)))
    assert job_state(other, tmp_path).kind == "other-config"  # trained under the old config: refused
    run_dir.checkpoint.unlink()
    assert job_state(other, tmp_path).kind == "new"  # nothing trained under it: the runner starts afresh


def test_a_resumed_runs_step_time_is_its_last_sessions_time_over_that_sessions_steps(tmp_path):
    from harness.jobs.grid import measured_seconds_per_step
    from harness.runs import RunTimings

    config = resolve("smoke", "metaworld", "dp")
    identity = RunIdentity("smoke", "button-press-topdown", "dp", "smoke", 0)
    record = _record(config, identity, tmp_path / "d.zarr")
    # Resumed at half its epochs, with no work clock (a record of the study's older code): its last
    # session trained half the steps.
    record.status, record.success_top_k, record.resumed_at_epochs = "complete", 10.0, [config.train.epochs // 2]
    record.timings = RunTimings(seconds_this_session=500.0, steps=200, data_wait_share=0.0, dataset_in_memory=True)
    RunDir.of(tmp_path, identity).write_record(record)
    assert measured_seconds_per_step(tmp_path)[("dp", "smoke")] == [pytest.approx(500.0 / 100)]


def test_a_checkpoint_carries_its_config_hash(tmp_path):
    torch = pytest.importorskip("torch")
    from helpers import policy_context_for_tests

    from harness.budgets import WindowSpec
    from harness.data.sampler import WindowSampler, compute_stats
    from harness.policy_factory import build_policy
    from harness.train.trainer import Trainer

    config = resolve("smoke", "metaworld", "dp")
    config = dataclasses.replace(config, train=dataclasses.replace(config.train, epochs=1))
    dataset = write_random_store(tmp_path / "d.zarr", config.image_size, episodes=1)
    run_dir = RunDir.of(tmp_path / "runs", RunIdentity("s", "t", "dp", "smoke", 0))

    def trainer(config_hash):
        torch.manual_seed(0)
        policy = build_policy(config, policy_context_for_tests(config))
        policy.fit_normalizer(compute_stats(dataset, ("action", "proprio")))
        return Trainer(policy, WindowSampler(dataset, WindowSpec(2, 2, 4), policy.obs_keys), config.train, run_dir,
                       seed=0, progress=False, config_hash=config_hash)

    trainer("aaaa").fit()
    assert torch.load(run_dir.checkpoint, weights_only=False)["config_hash"] == "aaaa"
    with pytest.raises(HarnessError, match="written under config aaaa, this run's is bbbb; re-run with --restart"):
        trainer("bbbb").load()


# --- 2. corrupted stores are caught before training ---------------------------------------------
@pytest.mark.parametrize("corruption", ["deleted chunk", "edited actions", "forged hash", "truncated chunk"])
def test_corrupted_store_is_one_clear_error_before_training(tmp_path, corruption):
    import zarr

    suite = type("S", (), {"name": "smoke"})()
    config = resolve("smoke", "metaworld", "dp")
    path = demo_path(tmp_path, suite, "reach", config)
    write_random_store(path, config.image_size)
    chunk = next(p for p in sorted((path / "data" / "rgb").rglob("*")) if p.is_file() and p.name != "zarr.json")
    if corruption == "deleted chunk":
        chunk.unlink()
    elif corruption == "truncated chunk":
        chunk.write_bytes(chunk.read_bytes()[:10])
    elif corruption == "edited actions":
        zarr.open_group(str(path), mode="r+")["data/action"][0] = 42.0
    else:
        group = zarr.open_group(str(path), mode="r+")
        group.attrs["content_hash"] = "f" * 64
    with pytest.raises(HarnessError, match=f"dataset {path} is corrupt"):
        ensure_demos(suite, "reach", config, tmp_path, progress=False)
    if corruption == "truncated chunk":  # the failed read leaves no pending zarr reads behind
        import asyncio

        from zarr.core.sync import sync

        async def pending():
            return [t for t in asyncio.all_tasks() if t is not asyncio.current_task() and not t.done()]

        assert sync(pending()) == []
    dataset, verified = ensure_demos(suite, "reach", config, tmp_path, progress=False, verify=False) \
        if corruption != "truncated chunk" else (None, False)
    assert not verified  # --no-verify is recorded as such


def test_a_clean_store_is_verified_and_recorded_so(tmp_path):
    suite = type("S", (), {"name": "smoke"})()
    config = resolve("smoke", "metaworld", "dp")
    path = demo_path(tmp_path, suite, "reach", config)
    digest = write_random_store(path, config.image_size).content_hash
    dataset, verified = ensure_demos(suite, "reach", config, tmp_path, progress=False)
    assert verified and dataset.content_hash == digest


# --- 4. --overwrite replaces only a demo store; a finished store is never replaced by a racer ----
def test_overwrite_refuses_a_folder_that_is_not_a_demo_store(tmp_path, capsys):
    source = tmp_path / "src"
    source.mkdir()
    (source / "main.py").write_text("print('precious')")
    rc, err = cli(capsys, "collect", "--suite", "smoke", "--task", "button-press-topdown", "--episodes", "1",
                  "--out", str(source), "--overwrite", "--quiet")
    assert rc == 2 and err == [f"error: output {source} is not a demo store; --overwrite replaces only a dataset, "
                               "never another folder"]
    assert (source / "main.py").read_text() == "print('precious')"
    store = write_random_store(tmp_path / "d.zarr", (8, 8)).path
    check_output_dir(store, overwrite=True)  # a demo store may be replaced


def test_a_concurrent_collection_does_not_replace_a_finished_store(tmp_path):
    out = tmp_path / "d.zarr"
    first, second = DemoWriter(out, {}), DemoWriter(out, {})  # both started before either finished
    episode = {"action": __import__("numpy").zeros((3, 2), "float32")}
    first.add_episode(episode, seed=0)
    second.add_episode(episode, seed=1)
    digest = first.commit()
    with pytest.raises(HarnessError, match="appeared while collecting"):
        second.commit()
    second.abort()
    assert DemoDataset(out).content_hash == digest


# --- 6. locks: a live holder makes the second process skip; a killed holder frees the lock -------
HOLD = "import sys, time; from harness.locks import Lock; Lock(sys.argv[1]).acquire(wait=False); print('held', " \
       "flush=True); time.sleep(60)"


def test_a_run_held_by_a_live_process_is_skipped_and_a_killed_holder_frees_it(tmp_path, capsys):
    identity = RunIdentity("smoke", "button-press-topdown", "dp", "smoke", 0)
    run_dir = RunDir.of(tmp_path / "runs", identity)
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(run_dir.lock)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        suite = type("S", (), {"name": "smoke", "check_task": lambda self, task: task})()
        assert run_one(suite, identity.task, resolve("smoke", "metaworld", "dp"), 0, tmp_path / "runs",
                       tmp_path / "data", progress=False) is None
        assert f"(in use by pid {holder.pid} on {HOST})" in capsys.readouterr().out
        assert Lock(run_dir.lock).is_held_elsewhere()
    finally:
        holder.kill()  # SIGKILL: no clean-up code runs
        holder.wait()
    assert not Lock(run_dir.lock).is_held_elsewhere()
    with Lock(run_dir.lock):
        pass


def test_the_grid_summary_counts_a_run_held_elsewhere_as_skipped_not_finished(tmp_path):
    from harness.jobs.grid import Grid, TrainJob, summary

    identities = [RunIdentity("smoke", "button-press-topdown", "dp", "smoke", seed) for seed in (0, 1, 2)]
    config = resolve("smoke", "metaworld", "dp")
    suite = type("S", (), {"name": "smoke"})()
    grid = Grid(train=[TrainJob(suite, identity.task, config, identity.seed) for identity in identities])
    outcomes = {str(identities[0]): ("done", ""), str(identities[1]): ("skipped", "in use by another process"),
                str(identities[2]): ("failed", "boom")}
    lines = summary(grid, outcomes, tmp_path)
    assert lines[0] == ("grid: 1 of 3 jobs finished, 1 failed, 1 skipped (held by another live process; "
                        "run again when it ends)"), lines


RECORD = Path(__file__).resolve().parent.parent / "results" / "first_command" / "with_blind_control" / "smoke" \
    / "button-press-topdown" / "dp" / "quick" / "seed_0" / "run.json"


def _running_job(root: Path):
    """A job whose run record says `running`, as a killed worker leaves it."""
    from harness.jobs.grid import TrainJob

    job = TrainJob(type("S", (), {"name": "smoke"})(), "button-press-topdown", resolve("smoke", "metaworld", "dp"), 0)
    run_dir = RunDir.of(root, job.identity)
    run_dir.path.mkdir(parents=True)
    run_dir.record_path.write_text(json.dumps({**json.loads(RECORD.read_text()), "status": "running"}))
    return job, run_dir


def test_a_stopped_ray_grid_waits_for_its_killed_worker_to_let_go_before_recording_the_run(tmp_path):
    """Ray's force-cancel and shutdown return before the worker process has exited and freed its
    run's lock: a worker that lets go a moment later still has its run recorded `interrupted`."""
    from harness.jobs.backends import _record_killed_runs

    job, run_dir = _running_job(tmp_path)
    worker = subprocess.Popen([sys.executable, "-c", HOLD.replace("time.sleep(60)", "time.sleep(1.0)"),
                               str(run_dir.lock)], stdout=subprocess.PIPE, text=True)
    assert worker.stdout.readline().strip() == "held"
    _record_killed_runs([job], tmp_path, Terminated())
    worker.wait()
    record = json.loads(run_dir.record_path.read_text())
    assert record["status"] == "interrupted" and record["error"] == "Terminated: stopped by SIGTERM", record


def test_a_stopped_ray_grid_leaves_a_run_whose_lock_stays_held(tmp_path, monkeypatch):
    from harness.jobs import backends

    monkeypatch.setattr(backends, "KILLED_WORKER_EXIT_SECONDS", 0.5)
    job, run_dir = _running_job(tmp_path)
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(run_dir.lock)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        backends._record_killed_runs([job], tmp_path, Terminated())
        assert json.loads(run_dir.record_path.read_text())["status"] == "running"
    finally:
        holder.kill()
        holder.wait()


READ_FOREVER = """
import argparse, sys
from harness import cli
from harness.data.demo_store import DemoDataset

def read_forever(args):
    arrays = DemoDataset(sys.argv[1]).arrays
    print("reading", flush=True)
    while True:
        for start in range(0, arrays["rgb"].shape[0], 3):
            arrays["rgb"][start:start + 3]

parser = argparse.ArgumentParser()
parser.set_defaults(func=read_forever)
cli.build_parser = lambda: parser
sys.exit(cli.main([]))
"""


def test_sigterm_during_zarr_reads_prints_one_line_not_asyncio_noise(tmp_path):
    write_random_store(tmp_path / "d.zarr", (32, 32), episodes=4, length=40)
    proc = subprocess.Popen([sys.executable, "-c", READ_FOREVER, str(tmp_path / "d.zarr")], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "reading"
    time.sleep(1.0)  # reads in flight on zarr's I/O thread
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143 and err.strip().splitlines() == ["error: terminated (SIGTERM)"], err


UNAWAITED_AT_SIGTERM = """
import argparse, sys
from harness import cli

async def read():  # a zarr read whose coroutine was made but not yet handed to zarr's loop
    pass

def stopped_mid_read(args):
    pending = read()  # held by the traceback until main's except block ends, as in zarr's sync wrapper
    raise cli.Terminated()

parser = argparse.ArgumentParser()
parser.set_defaults(func=stopped_mid_read)
cli.build_parser = lambda: parser
sys.exit(cli.main([]))
"""


def test_a_read_coroutine_left_unawaited_by_sigterm_prints_no_warning():
    """The CI run of stop 49 met this under load: the signal landed between zarr making a read's
    coroutine and scheduling it, and Python's four-line "never awaited" warning followed the error."""
    proc = subprocess.run([sys.executable, "-c", UNAWAITED_AT_SIGTERM], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 143 and proc.stderr.strip().splitlines() == ["error: terminated (SIGTERM)"], proc.stderr


def test_a_second_collector_waits_for_the_first(tmp_path):
    """The holder lets go only once the second has said it waits (no sleep to outlast on a busy machine)."""
    lock = tmp_path / ".d.zarr.lock"
    holder = subprocess.Popen([sys.executable, "-c", HOLD.replace("time.sleep(60)", "sys.stdin.read()"), str(lock)],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "held"
    waited = []

    def on_wait(who: str) -> None:
        waited.append(who)
        holder.stdin.close()  # the holder ends, and its lock with it

    second = Lock(lock)
    try:
        assert second.acquire(wait=True, poll_seconds=0.1, on_wait=on_wait)
        second.release()
    finally:
        holder.kill()
        holder.wait()
    assert waited == [f"pid {holder.pid} on {HOST}"]


# --- 7. leftovers of killed processes are removed; results keep the user's umask ------------------
def test_stale_temps_of_dead_processes_are_removed_and_live_ones_kept(tmp_path):
    dead, alive = dead_pid(), os.getpid()
    stale_file = tmp_path / "checkpoints" / f".latest.pt.{HOST}.{dead}.k2j4.tmp.pt"
    stale_dir = tmp_path / f".100x100.zarr.{HOST}.{dead}.tmp"
    live = tmp_path / f".run.json.{HOST}.{alive}.abcd.tmp.json"
    other_host = tmp_path / f".run.json.elsewhere.{dead}.abcd.tmp.json"
    for path in (stale_file, live, other_host):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("")
    (stale_dir / "data").mkdir(parents=True)
    (tmp_path / "run.json").write_text("{}")
    assert sorted(remove_stale_temps(tmp_path)) == sorted([stale_file, stale_dir])
    assert live.exists() and other_host.exists() and (tmp_path / "run.json").exists()


def test_atomic_writes_keep_the_umask(tmp_path):
    previous = os.umask(0o022)
    try:
        write_text_atomic(tmp_path / "table.md", "x")
    finally:
        os.umask(previous)
    assert (tmp_path / "table.md").stat().st_mode & 0o777 == 0o644


def test_files_written_together_are_all_new_or_all_old(tmp_path):
    """An RL expert's agent, statistics and record: a writer that fails leaves every old file and no
    temp; otherwise all are new, with the user's umask like any atomic write."""
    from harness.atomic import write_atomic_together

    agent, record = tmp_path / "expert.zip", tmp_path / "expert.json"
    agent.write_text("old agent")
    record.write_text("old record")

    def fails(tmp):
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_atomic_together({agent: lambda tmp: tmp.write_text("new agent"), record: fails})
    assert (agent.read_text(), record.read_text()) == ("old agent", "old record")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["expert.json", "expert.zip"]
    previous = os.umask(0o022)
    try:
        write_atomic_together({agent: lambda tmp: tmp.write_text("new agent"),
                               record: lambda tmp: tmp.write_text("new record")})
    finally:
        os.umask(previous)
    assert (agent.read_text(), record.read_text()) == ("new agent", "new record")
    assert {p.stat().st_mode & 0o777 for p in (agent, record)} == {0o644}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["expert.json", "expert.zip"]


# --- 5. broken run directories: one error line, never a traceback --------------------------------
def test_broken_run_records_and_weights_are_one_error_line(tmp_path, capsys):
    pytest.importorskip("torch")
    config = resolve("smoke", "metaworld", "dp")
    identity = RunIdentity("smoke", "button-press-topdown", "dp", "smoke", 0)
    run_dir = RunDir.of(tmp_path / "runs", identity)
    dataset = write_random_store(tmp_path / "d.zarr", config.image_size)
    record = _record(config, identity, dataset.path)
    record.status = "complete"
    record.success_top_k, record.top_k = 0.5, 5
    run_dir.write_record(record)
    run_dir.weights.parent.mkdir(parents=True)
    for content in (b"", b"\x80garbage", b"PK\x03\x04truncated"):
        run_dir.weights.write_bytes(content)
        rc, err = cli(capsys, "eval", "--run", str(run_dir.path), "--episodes", "1")
        assert rc == 2 and len(err) == 1 and "cannot be loaded" in err[0], err
    run_dir.record_path.write_text("{not json")
    rc, err = cli(capsys, "eval", "--run", str(run_dir.path))
    assert rc == 2 and len(err) == 1 and "is not a readable run record (JSONDecodeError)" in err[0]
    for broken in ({"suite": "smoke"}, {**record.to_json(), "evaluations": None},
                   {**record.to_json(), "seed": "zero"}):
        run_dir.record_path.write_text(json.dumps(broken))
        rc, err = cli(capsys, "eval", "--run", str(run_dir.path))
        assert rc == 2 and len(err) == 1 and str(run_dir.record_path) in err[0], err
    for config_value in (None, "s", [], {}, {**record.to_json()["config"], "horizons": {"obs": "two", "action": 2,
                                                                                       "pred": 4}}):
        run_dir.record_path.write_text(json.dumps({**record.to_json(), "config": config_value}))
        rc, err = cli(capsys, "eval", "--run", str(run_dir.path))
        assert rc == 2 and len(err) == 1 and "config" in err[0] and str(run_dir.record_path) in err[0], err
    run_dir.record_path.write_bytes(b"\xff\xfe")
    rc, err = cli(capsys, "report", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "report"))
    assert rc == 2 and err == [f"error: no completed runs under {tmp_path / 'runs'}; train some with `harness run`"]
    assert not list((tmp_path / "report").iterdir())  # nothing half-written
