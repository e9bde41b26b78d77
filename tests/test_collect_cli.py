"""`harness collect` and `harness list` end to end on the real Meta-World simulator."""

import importlib.util
import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from harness.cli import main
from harness.data.demo_store import DemoDataset

SUMMARY = re.compile(r"^expert success \d+\.\d% \((\d+)/(\d+) attempts\); dataset hash ([0-9a-f]{64})$")


def collect(out, seed, capsys, *extra):
    rc = main(["collect", "--suite", "metaworld", "--task", "reach", "--episodes", "2", "--seed", str(seed),
               "--out", str(out), "--image-size", "32x32", "--quiet", *extra])
    captured = capsys.readouterr()
    return rc, captured.out.strip().splitlines(), captured.err.strip().splitlines()


@pytest.mark.sim
def test_same_seed_same_hash_other_seed_other_layouts(tmp_path, capsys):
    rc, out_a, _ = collect(tmp_path / "a.zarr", 0, capsys)
    assert rc == 0
    match = SUMMARY.match(out_a[-1])
    assert match, out_a
    _, _, hash_a = match.groups()
    _, out_b, _ = collect(tmp_path / "b.zarr", 0, capsys)
    _, out_c, _ = collect(tmp_path / "c.zarr", 1, capsys)
    hash_b, hash_c = SUMMARY.match(out_b[-1]).group(3), SUMMARY.match(out_c[-1]).group(3)
    assert hash_a == hash_b != hash_c

    a, c = DemoDataset(tmp_path / "a.zarr"), DemoDataset(tmp_path / "c.zarr")
    assert a.verify() == hash_a
    goal_a = a.read("state", 0, 1)[0, -3:]
    goal_c = c.read("state", 0, 1)[0, -3:]
    assert np.linalg.norm(goal_a - goal_c) > 1e-3  # reach's goal position moved with the seed
    assert a.attrs["seed"] == 0 and list(a.episode_seeds) == [0, 1]
    assert list(c.episode_seeds) == [100_000, 100_001]
    for key in ("simulator_versions", "expert", "image_size", "camera", "provenance", "content_hash"):
        assert key in a.attrs
    assert a.attrs["simulator_versions"]["metaworld"] == "3.1.1"
    assert a.attrs["camera"]["name"] == "corner2"
    # What else the pixels depend on: the OpenGL implementation and the CPU it compiled for.
    assert all(a.attrs["renderer"][key] for key in ("vendor", "renderer", "version"))
    assert "flags" in a.attrs["provenance"]["cpu"]
    assert a.read("rgb", 0, 1).shape == (1, 32, 32, 3)


def _numpy_kernel_features() -> list[str]:
    """The SIMD extensions numpy dispatches to on this CPU beyond its baseline (AVX2, AVX-512, ...)."""
    from numpy.core._multiarray_umath import __cpu_baseline__, __cpu_features__

    return [name for name, found in __cpu_features__.items() if found and name not in __cpu_baseline__]


@pytest.mark.sim
@pytest.mark.slow  # a collection per suite in subprocesses with numpy's SIMD kernels switched
@pytest.mark.parametrize("suite, task, openblas_core", [
    ("metaworld", "button-press-topdown", "Haswell"),
    # robosuite's own controller runs through OpenBLAS, whose kernels are the CPU's: only numpy's are switched.
    ("robosuite", "lift", None),
])
def test_the_hash_does_not_depend_on_numpys_simd_kernels(tmp_path, suite, task, openblas_core):
    """Hosts with and without AVX-512 run other numpy kernels, and its transcendental functions
    round differently: np.tan was 1 ULP off at 30 degrees, which moved Meta-World's focal length and
    so its point clouds, and robosuite's expert's trigonometry moved its actions. One demo collected
    with every numpy kernel beyond the baseline switched off (and, for Meta-World, OpenBLAS's AVX2
    kernels, as on an AVX2 host) must hash as with them on."""
    if suite == "robosuite":
        pytest.importorskip("robosuite")
    baseline = {"NPY_DISABLE_CPU_FEATURES": " ".join(_numpy_kernel_features()),
                **({"OPENBLAS_CORETYPE": openblas_core} if openblas_core else {})}
    hashes = []
    for out, env in (("all.zarr", {}), ("baseline.zarr", baseline)):
        args = ["collect", "--suite", suite, "--task", task, "--episodes", "1", "--seed", "0", "--image-size", "84x84",
                "--quiet", "--out", out]
        code = f"import sys\nfrom harness.cli import main\nsys.exit(main({args!r}))"
        proc = _run_cli_in_subprocess(code, env, tmp_path)
        assert proc.returncode == 0, proc.stderr
        summary = SUMMARY.match(proc.stdout.strip().splitlines()[-1])
        assert summary, proc.stdout
        hashes.append(summary.group(3))
    assert hashes[0] == hashes[1]


@pytest.mark.sim
def test_existing_output_is_refused_and_untouched(tmp_path, capsys):
    out = tmp_path / "a.zarr"
    assert collect(out, 0, capsys)[0] == 0
    before = DemoDataset(out).content_hash
    rc, stdout, stderr = collect(out, 1, capsys)
    assert rc == 2 and stdout == [] and len(stderr) == 1
    assert stderr[0].startswith("error: ") and "--overwrite" in stderr[0]
    assert DemoDataset(out).content_hash == before
    assert collect(out, 1, capsys, "--overwrite")[0] == 0
    assert DemoDataset(out).content_hash != before


@pytest.mark.parametrize("argv, message", [
    (["--suite", "metaworld", "--task", "no-such-task"], "unknown task 'no-such-task'"),
    (["--suite", "nosuite", "--task", "reach"], "unknown suite 'nosuite'"),
    (["--suite", "metaworld", "--task", "reach", "--image-size", "big"], "--image-size must look like"),
])
def test_bad_input_is_one_error_line(tmp_path, capsys, argv, message):
    rc = main(["collect", *argv, "--out", str(tmp_path / "x.zarr"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and message in err[0]
    assert not (tmp_path / "x.zarr").exists()


def _run_cli_in_subprocess(code, env_extra, tmp_path):
    env = {**os.environ, **env_extra}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path,
                          timeout=120)


def test_missing_simulator_is_one_error_line(tmp_path):
    code = ("import sys; sys.modules['metaworld'] = None\n"
            "from harness.cli import main\n"
            "sys.exit(main(['collect', '--suite', 'metaworld', '--task', 'reach', '--out', 'x.zarr']))")
    proc = _run_cli_in_subprocess(code, {}, tmp_path)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1
    assert "Meta-World is not installed" in lines[0] and "pip install" in lines[0]


@pytest.mark.sim
def test_broken_gl_backend_is_one_error_line(tmp_path):
    code = ("import sys\nfrom harness.cli import main\n"
            "sys.exit(main(['collect', '--suite', 'metaworld', '--task', 'reach', '--out', 'x.zarr']))")
    proc = _run_cli_in_subprocess(code, {"MUJOCO_GL": "no-such-backend"}, tmp_path)
    lines = [line for line in proc.stderr.strip().splitlines() if line.startswith("error:")]
    assert proc.returncode == 2 and len(lines) == 1 and "harness doctor" in lines[0]
    assert not (tmp_path / "x.zarr").exists()


def test_list_json_shows_groups_of_the_paper(capsys):
    assert main(["list", "--json"]) == 0
    listing = json.loads(capsys.readouterr().out)
    groups = listing["suites"]["metaworld"]["groups"]
    assert [len(groups[g]) for g in ("medium", "hard", "hard++")] == [11, 5, 5]
    assert "metaworld-scripted" in listing["experts"]


def test_list_text(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "metaworld" in out and "hard++ [paper] (5)" in out


@pytest.mark.sim
@pytest.mark.slow  # renders with every headless GL backend, OSMesa's software one included
def test_doctor_renders_here(capsys):
    assert main(["doctor"]) == 0
    out = capsys.readouterr().out
    assert "GL backend egl     ok" in out
    if importlib.util.find_spec("robosuite"):  # the doctor renders every installed suite
        assert "suite robosuite ok   lift: rendered [64, 64, 3] RGB-D" in out
    if importlib.util.find_spec("gymnasium_robotics"):
        assert "suite adroit    ok   door: rendered [64, 64, 3] RGB-D" in out
    if importlib.util.find_spec("mani_skill"):  # through Vulkan, not GL
        assert "suite maniskill ok   PickCube: rendered [64, 64, 3] RGB-D" in out


@pytest.mark.parametrize("successes", [4, 16, 25, 47])
def test_attempts_allowed_fall_short_less_than_once_in_a_thousand(successes):
    """A collection gives up after the attempts an expert of its measured success needs, planned with the
    success's lower 95% bound (Clopper-Pearson; scipy's beta quantile, pinned here): at that rate it falls
    short of the demos asked for at most 1e-3 of the time (counted on 200,000 binomial draws)."""
    from harness.data.collect import (
        ATTEMPTS_PER_DEMO,
        SHORTFALL_PROBABILITY,
        MeasuredSuccess,
        attempts_allowed,
        success_lower_bound,
    )

    measured = MeasuredSuccess(successes, 50)
    bound = success_lower_bound(measured)
    assert bound == pytest.approx({4: 0.02779, 16: 0.21210, 25: 0.37625, 47: 0.85216}[successes], abs=2e-5)
    attempts = attempts_allowed(30, measured)
    assert attempts >= ATTEMPTS_PER_DEMO * 30
    draws = np.random.default_rng(0)
    assert (draws.binomial(attempts, bound, 200_000) < 30).mean() < 2 * SHORTFALL_PROBABILITY
    if attempts > ATTEMPTS_PER_DEMO * 30:  # the smallest such n: one fewer falls short more often than that
        from harness.data.collect import _fewer_than

        assert _fewer_than(30, attempts - 1, bound) >= SHORTFALL_PROBABILITY > _fewer_than(30, attempts, bound)
    assert attempts_allowed(30, None) == ATTEMPTS_PER_DEMO * 30


def test_a_collection_no_seed_can_hold_is_refused_up_front():
    from harness.data.collect import MeasuredSuccess, attempts_allowed
    from harness.errors import HarnessError

    with pytest.raises(HarnessError, match="would need more than 100,000 attempts for 30 demos"):
        attempts_allowed(30, MeasuredSuccess(1, 100_000))
    with pytest.raises(HarnessError, match="measured success is 0/50"):
        attempts_allowed(30, MeasuredSuccess(0, 50))
