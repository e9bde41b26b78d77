"""Experiment loggers: an explicit choice, each writing its real files inside the run directory."""

import sys

import pytest

from harness.errors import HarnessError
from harness.runs import RunDir, RunIdentity
from harness.train.loggers import open_logger


@pytest.fixture()
def run_dir(tmp_path):
    return RunDir.of(tmp_path / "runs", RunIdentity("smoke", "t", "dp", "smoke", 0))


def test_none_writes_nothing(run_dir):
    logger = open_logger("none", run_dir, "r", {})
    logger.log({"train/loss": 1.0}, 1)
    logger.close()
    assert not run_dir.path.exists()


def test_tensorboard_writes_event_files_with_numeric_metrics_only(run_dir):
    pytest.importorskip("tensorboard")
    logger = open_logger("tensorboard", run_dir, "r", {})
    logger.log({"train/loss": 0.5, "train/phase": "main", "train/epoch": 1}, 3)
    logger.close()
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir.tensorboard))
    events.Reload()
    assert set(events.Tags()["scalars"]) == {"train/loss", "train/epoch"}
    assert [e.step for e in events.Scalars("train/loss")] == [3]


def test_wandb_stays_offline_inside_the_run_directory(run_dir, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.delenv("WANDB_MODE", raising=False)
    logger = open_logger("wandb", run_dir, "smoke/t/dp", {"lr": 1e-4})
    assert logger.run.settings.mode == "offline"
    logger.log({"eval/success_rate": 0.25}, 2)
    logger.close()
    assert list((run_dir.path / "wandb" / "wandb").glob("offline-run-*"))


def test_unknown_or_missing_logger_is_one_clear_error(run_dir, monkeypatch):
    with pytest.raises(HarnessError, match="unknown logger 'mlflow'"):
        open_logger("mlflow", run_dir, "r", {})
    monkeypatch.setitem(sys.modules, "wandb", None)  # as if not installed
    with pytest.raises(HarnessError, match=r"pip install -e '\.\[wandb\]'"):
        open_logger("wandb", run_dir, "r", {})
