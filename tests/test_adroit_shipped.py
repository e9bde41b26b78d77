"""The Adroit experts the repository ships (experts/trained/adroit/<task>/): each loads after its files'
sha256 check, collects demonstrations that succeed, and `harness run --suite adroit --budget smoke` runs
end to end on one of them (Door) with no HARNESS_EXPERTS, as on a fresh clone."""

import re

import pytest

from harness import provenance

pytestmark = [pytest.mark.sim, pytest.mark.slow]

pytest.importorskip("gymnasium_robotics")
pytest.importorskip("stable_baselines3")

# Every expert the repository ships: Door, Hammer and Pen (Pen's below the paper's, issue 32).
SHIPPED = tuple(sorted(path.parent.name for path in
                       (provenance.REPO_ROOT / "experts" / "trained" / "adroit").glob("*/expert.json")))


def test_the_paper_tasks_experts_are_shipped():
    assert {"door", "hammer", "pen"} <= set(SHIPPED)


@pytest.fixture(autouse=True)
def shipped_experts(monkeypatch):
    monkeypatch.delenv("HARNESS_EXPERTS", raising=False)


@pytest.fixture(scope="module")
def suite():
    from harness import registry

    return registry.get("suites", "adroit")()


@pytest.mark.parametrize("task", SHIPPED)
def test_a_shipped_expert_collects_successful_demos(suite, task, tmp_path):
    from experts.sb3_rl import ExpertRecord, experts_root
    from harness.data.collect import collect
    from harness.data.demo_store import DemoDataset

    folder = experts_root() / "adroit" / task
    record = ExpertRecord.read(folder / "expert.json")
    assert record.finished and record.suite == "adroit" and record.task == task
    # Small enough to ship, and only the expert: a training's checkpoint, replay buffer and lock (if one
    # was resumed in this folder) are git-ignored.
    shipped = {*record.loaded_from, "expert.json", "learning_curve.png"}
    names = {path.name for path in folder.iterdir()}
    assert shipped <= names and all(name.startswith("checkpoint") or name in ("replay_buffer.pkl", ".lock")
                                    for name in names - shipped)
    assert all((folder / name).stat().st_size < 5_000_000 for name in shipped)
    result = collect(suite, task, episodes=2, seed=0, out=tmp_path / "demos.zarr", image_size=(84, 84),
                     progress=False)
    assert result.stats.successes == 2
    demos = DemoDataset(tmp_path / "demos.zarr")
    assert demos.n_episodes == 2 and demos.attrs["expert"] == "adroit-rl"
    assert demos.attrs["expert_successes"] == 2


def test_screening_attempts_without_rendering_keeps_the_same_store(suite, tmp_path):
    """Pen's expert (below one half measured) screens its attempts physics-only; the store is the one an
    unscreened collection writes, episode for episode: rendering does not change the physics."""
    from experts.sb3_rl import ExpertRecord, experts_root
    from harness.data.collect import MeasuredSuccess, collect, screens_attempts
    from harness.data.demo_store import DemoDataset

    record = ExpertRecord.read(experts_root() / "adroit" / "pen" / "expert.json")
    assert record.success < 0.5
    results = {screen: collect(suite, "pen", episodes=2, seed=0, out=tmp_path / f"screen_{screen}.zarr",
                               image_size=(48, 48), screen=screen, progress=False) for screen in (False, None)}
    assert results[False].content_hash == results[None].content_hash
    assert results[False].stats == results[None].stats and results[None].stats.attempts > 2
    assert DemoDataset(tmp_path / "screen_None.zarr").attrs["expert_attempts"] == results[False].stats.attempts
    assert screens_attempts(MeasuredSuccess(4, 50)) and not screens_attempts(MeasuredSuccess(42, 50))
    assert not screens_attempts(None)


def test_a_replaced_expert_file_is_refused_before_it_is_loaded(tmp_path, monkeypatch):
    """A shipped expert copied elsewhere loads; with its agent's bytes changed, it is one clear error."""
    import shutil

    from experts.sb3_rl import experts_root
    from harness import registry
    from harness.errors import HarnessError

    copy = tmp_path / "adroit" / "door"
    shutil.copytree(experts_root() / "adroit" / "door", copy)
    monkeypatch.setenv("HARNESS_EXPERTS", str(tmp_path))
    expert_class = registry.get("experts", "adroit-rl")
    expert = expert_class("door")
    assert expert.measured_success.successes > 0 and re.fullmatch(r"PPO, \d\.\d\d M steps, \d\.\d MB", expert.summary)
    (copy / "expert.zip").write_bytes((copy / "expert.zip").read_bytes() + b"\0")
    with pytest.raises(HarnessError, match="expert.zip is not the file expert.json records"):
        expert_class("door")


def test_the_adroit_suite_runs_end_to_end_on_shipped_experts(tmp_path):
    from harness.cli import main
    from harness.runs import read_record

    # One task: each shipped expert's collection is tested above, and the default task list (every paper task,
    # all shipped) by test_adroit_suite's dry run; this proves collect -> train -> evaluate on the suite.
    assert main(["run", "--suite", "adroit", "--tasks", "door", "--budget", "smoke", "--policies", "dp",
                 "--out", str(tmp_path / "runs"), "--data", str(tmp_path / "data"), "--quiet"]) == 0
    ran = {path.parent.parent.parent.name for path in (tmp_path / "runs" / "adroit").glob("*/dp/smoke/seed_0")}
    assert ran == {"door"}
    for task in ran:
        record = read_record(tmp_path / "runs" / "adroit" / task / "dp" / "smoke" / "seed_0" / "run.json")
        assert record.finished_ok, task
        # Its demos came from the shipped expert, at the success collection measured.
        assert record.dataset.expert_success_rate > 0, task
