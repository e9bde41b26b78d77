"""The job grid end to end on the real simulator: a local Ray with 2 CPUs whose job worker is killed
mid-training (Ray retries it; the run resumes from its checkpoint; the tables equal the local
backend's), a grid stopped by SIGTERM and re-run (nothing finished is redone), and the dry run."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from harness.atomic import HOST
from harness.locks import Lock

# End to end: grids of training runs, on the local backend and a real local Ray, stopped by SIGTERM.
pytestmark = [pytest.mark.sim, pytest.mark.slow]

SMOKE_TWO_SEEDS = ["run", "--suite", "smoke", "--budget", "smoke", "--policies", "dp", "--seeds", "2", "--quiet"]


def harness(*argv, env_extra=None, **kwargs):
    env = {**os.environ, "OMP_NUM_THREADS": "1", **(env_extra or {})}  # both backends: one torch thread per job
    return subprocess.Popen([sys.executable, "-m", "harness.cli", *argv], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, **kwargs)


def run_dir(root: Path, seed: int) -> Path:
    return root / "smoke" / "button-press-topdown" / "dp" / "smoke" / f"seed_{seed}"


def record(root: Path, seed: int) -> dict:
    return json.loads((run_dir(root, seed) / "run.json").read_text())


def wait_for(condition, seconds: float, what: str, process=None):
    deadline = time.time() + seconds
    while time.time() < deadline:
        if condition():
            return
        if process is not None and process.poll() is not None:
            pytest.fail(f"{what}: the process ended first:\n{process.stdout.read()}")
        time.sleep(0.2)
    pytest.fail(f"timed out waiting for {what}")


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """One demo cache for every grid of this module (the first grid collects it)."""
    return tmp_path_factory.mktemp("grid") / "data"


@pytest.fixture(scope="module")
def local_grid(data, tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "runs"
    proc = harness(*SMOKE_TWO_SEEDS, "--out", str(out), "--data", str(data))
    output = proc.communicate(timeout=900)[0]
    assert proc.returncode == 0, output
    assert "grid: 2 of 2 jobs finished, 0 failed" in output
    return out


def test_ray_retries_a_killed_worker_and_the_run_resumes_from_its_checkpoint(data, local_grid, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "runs"
    proc = harness(*SMOKE_TWO_SEEDS, "--backend", "ray", "--ray-cpus", "2", "--out", str(out), "--data", str(data))
    try:
        # Mid-training: seed 0 has a checkpoint and a few evaluations; kill the process holding its lock.
        first = run_dir(out, 0)
        wait_for(lambda: (first / "eval.jsonl").exists() and len((first / "eval.jsonl").read_text().splitlines()) >= 3,
                 600, "seed 0 to reach its third evaluation", proc)
        host, pid = (first / ".lock").read_text().split()
        os.kill(int(pid), signal.SIGKILL)
        output = proc.communicate(timeout=900)[0]
        assert proc.returncode == 0, output
        assert "grid: 2 of 2 jobs finished, 0 failed" in output
        assert "ray: started a local Ray with 2 CPUs" in output
    finally:
        if proc.poll() is None:
            proc.kill()
    resumed = record(out, 0)
    assert resumed["status"] == "complete" and resumed["resumed_at_epochs"], resumed["resumed_at_epochs"]
    assert 0 < resumed["resumed_at_epochs"][0] < 10  # from its checkpoint, not from scratch
    assert record(out, 1)["resumed_at_epochs"] == []
    for seed in (0, 1):
        ours, theirs = record(out, seed), record(local_grid, seed)
        assert [e["success_rate"] for e in ours["evaluations"]] == [e["success_rate"] for e in theirs["evaluations"]]
        losses = [json.loads(line)["loss"] for line in (run_dir(out, seed) / "train.jsonl").read_text().splitlines()]
        local = [json.loads(line)["loss"] for line in (run_dir(local_grid, seed) / "train.jsonl").read_text()
                 .splitlines()]
        assert losses == pytest.approx(local, rel=1e-5)
    for table in ("per_task_smoke.md", "summary.md", "results_long.csv"):
        assert (out / "report" / table).read_text() == (local_grid / "report" / table).read_text(), table


def test_sigterm_stops_the_grid_and_a_rerun_redoes_nothing_finished(data, tmp_path):
    out = tmp_path / "runs"
    proc = harness(*SMOKE_TWO_SEEDS, "--out", str(out), "--data", str(data))
    wait_for(lambda: (run_dir(out, 0) / "run.json").exists() and record(out, 0)["status"] == "complete"
             and (run_dir(out, 1) / "checkpoints" / "latest.pt").exists(), 600,
             "seed 0 to finish and seed 1 to write its first checkpoint", proc)
    proc.send_signal(signal.SIGTERM)
    output = proc.communicate(timeout=120)[0]
    assert proc.returncode == 143, output
    finished = record(out, 0)
    # stopped from outside, not failed: no traceback, and the re-run says it resumes an interrupted run
    assert record(out, 1)["status"] == "interrupted" and record(out, 1)["traceback"] is None
    assert record(out, 1)["error"] == "Terminated: stopped by SIGTERM"
    # The dry run lists the interrupted run with its checkpoint's epoch, and, while another live process
    # holds its lock, as running there (this command would skip it; its share left is counted apart).
    plan = harness(*SMOKE_TWO_SEEDS, "--out", str(out), "--data", str(data), "--dry-run").communicate(timeout=120)[0]
    assert "(1 done, 0 running in another process, 1 to resume, 0 new" in plan, plan
    assert re.search(r"\n  resume: smoke/button-press-topdown/dp/smoke/seed_1, checkpointed at epoch \d+ of \d+\n",
                     plan), plan
    holder = Lock(run_dir(out, 1) / ".lock")
    assert holder.acquire(wait=False)
    try:
        plan = harness(*SMOKE_TWO_SEEDS, "--out", str(out), "--data", str(data), "--dry-run").communicate(
            timeout=120)[0]
    finally:
        holder.release()
    assert "(1 done, 1 running in another process, 0 to resume, 0 new" in plan, plan
    assert f"\n  running: smoke/button-press-topdown/dp/smoke/seed_1 (pid {os.getpid()} on {HOST}), checkpointed at " \
           "epoch " in plan, plan
    assert "dp @ smoke: 0 job(s) to run" in plan and " left of the runs in another process" in plan, plan
    rerun = harness(*SMOKE_TWO_SEEDS, "--out", str(out), "--data", str(data))
    output = rerun.communicate(timeout=900)[0]
    assert rerun.returncode == 0, output
    assert f"skip {run_dir(out, 0)} (complete)" in output
    assert f"resume {run_dir(out, 1)} " in output and "it was interrupted (status 'interrupted'" in output
    assert record(out, 0) == finished  # not redone, not even rewritten
    assert record(out, 1)["status"] == "complete"


def test_dry_run_plans_without_work_and_counts_what_is_done(local_grid, data, tmp_path):
    copy = tmp_path / "runs"
    shutil.copytree(local_grid, copy)
    proc = harness(*SMOKE_TWO_SEEDS, "--seeds", "3", "--out", str(copy), "--data", str(data), "--dry-run")
    output = proc.communicate(timeout=120)[0]
    assert proc.returncode == 0, output
    # The training demos and the vision probe's held-out ones, both collected by the first grid.
    assert "3 training jobs (2 done, 0 running in another process, 0 to resume, 1 new, 0 held by another config); " \
           "2 datasets (0 to collect)" in output
    assert "dp @ smoke: 1 job(s) to run" in output and "2 finished run(s) here" in output
    assert not run_dir(copy, 2).exists()
    proc = harness("run", "--suite", "all", "--seeds", "3", "--budget", "paper", "--out", str(tmp_path / "none"),
                   "--dry-run")
    output = proc.communicate(timeout=120)[0]
    # The headline command plans the paper's Table 1 methods and the blind control: 5 policies x 3 seeds
    # x (21 Meta-World tasks + ManiSkill's PickCube and PegInsertionSide at two success levels + Adroit's
    # Door, Hammer and Pen, whose experts are shipped).
    assert proc.returncode == 0 and "405 training jobs" in output and "suites adroit,maniskill,metaworld" in output, \
        output
    assert "\ntasks: adroit door,hammer,pen; maniskill PegInsertionSide-grasp,PegInsertionSide-align,PickCube; " \
           "metaworld basketball," in output
    # no demos yet: the step count is a guess, and says so
    assert "steps a job (mean " in output and "(guessing 100 frames a demo until its demos exist)" in output
    assert output.startswith("policies: h3dp,dp,dp_depth,dp3,dp-blind (default: the paper's Table 1 methods and "
                             "the blind control")
    # ManiSkill's tasks that cannot run here stay listed, each with its reason.
    assert "skipped: task maniskill/Hang: a ManiSkill2 soft-body task" in output
    assert "skipped: task maniskill/TurnFaucet: " in output  # its assets (an online download), or its expert
    # Suites outside the paper are run by name, never by `--suite all`.
    assert "skipped: suite robosuite: not a benchmark of the paper; run it by name (--suite robosuite)" in output
    # Every Adroit task of the paper has a shipped expert: none is skipped.
    assert "skipped: task adroit/" not in output
    assert not (tmp_path / "none").exists()
    # A fresh results root estimates from the repository's committed records of the same policy and budget.
    proc = harness("run", "--suite", "metaworld", "--tasks", "button-press-topdown", "--policies", "dp",
                   "--budget", "cpu", "--out", str(tmp_path / "none"), "--dry-run")
    output = proc.communicate(timeout=120)[0]
    assert proc.returncode == 0 and "committed run(s) in results/runs, measured where they ran)" in output, output
    assert "estimated: " in output and "no time estimate yet" not in output
