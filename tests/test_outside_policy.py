"""A policy from an outside package (tests/ext_policy) is listed, trained and evaluated through the
`harness.policies` entry point, with no edit of this repository."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

# pip-installs an outside package into a fresh environment, then trains its policy end to end.
pytestmark = pytest.mark.slow

PACKAGE = Path(__file__).parent / "ext_policy"


@pytest.fixture(scope="module")
def outside_env(tmp_path_factory):
    target = tmp_path_factory.mktemp("site")
    # Build with this environment's setuptools when it has one (no download), else in isolation.
    isolation = [] if importlib.util.find_spec("setuptools") is None else ["--no-build-isolation"]
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", *isolation,
                    "--target", str(target), str(PACKAGE)], check=True, capture_output=True, timeout=300)
    return {**os.environ, "PYTHONPATH": f"{target}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}


def harness(env, *args, cwd=None):
    return subprocess.run([sys.executable, "-m", "harness.cli", *args], env=env, capture_output=True, text=True,
                          timeout=900, cwd=cwd)


def test_outside_policy_is_listed(outside_env):
    proc = harness(outside_env, "list", "--json")
    assert proc.returncode == 0, proc.stderr
    policies = json.loads(proc.stdout)["policies"]
    assert policies["bc_mlp"]["source"] == "h3dp-bench-bc-mlp"
    assert "dp" in policies


@pytest.mark.sim
def test_outside_policy_trains_and_evaluates(outside_env, tmp_path):
    proc = harness(outside_env, "run", "--suite", "smoke", "--policies", "bc_mlp", "--budget", "smoke",
                   "--out", str(tmp_path / "runs"), "--data", str(tmp_path / "data"), "--quiet")
    assert proc.returncode == 0, proc.stderr[-2000:]
    record = json.loads(next((tmp_path / "runs").rglob("run.json")).read_text())
    assert record["status"] == "complete" and record["policy"] == "bc_mlp"
    assert [e["epoch"] for e in record["evaluations"]] == list(range(11))
    assert (tmp_path / "runs" / "report" / "per_task_smoke.tex").exists()
