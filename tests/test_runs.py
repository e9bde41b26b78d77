"""The typed run record: its JSON form round-trips, and the committed records read as RunRecords."""

import dataclasses
import json
from pathlib import Path

import pytest

from harness.errors import HarnessError
from harness.runs import RunRecord, finished_records, read_record

RESULTS = Path(__file__).resolve().parent.parent / "results" / "runs"


def _the_fields_of(value, stored):
    """`value` with, at every level, only the keys `stored` has (a record read from an older file
    holds the fields added since at their defaults)."""
    if isinstance(value, dict) and isinstance(stored, dict):
        return {key: _the_fields_of(value[key], stored[key]) for key in stored if key in value}
    return value


def test_committed_records_read_and_round_trip():
    records = finished_records(RESULTS)
    assert records, "results/runs holds finished run records"
    for record, path in records:
        assert record.identity.budget == path.parent.name and path.name == f"seed_{record.identity.seed}"
        stored = json.loads((path / "run.json").read_text())
        again = RunRecord.from_json(record.to_json(), "round trip")
        assert again.to_json() == record.to_json()
        # What the file holds is what the record holds (fields added since then take their defaults).
        assert _the_fields_of(record.to_json(), stored) == stored
        assert read_record(path / "run.json").config_hash == record.config.hash()


def test_committed_histories_read_as_typed_rows_and_write_back_the_same_lines():
    """eval.jsonl as Evaluations (their episodes as EpisodeResults), train.jsonl as EpochRows: each
    row's JSON form is the line on disk, so the trainer rewrites the logs as it always did."""
    from harness.runs import EpisodeResult, EpochRow, Evaluation, RunDir, read_jsonl

    logs = 0
    for _, path in finished_records(RESULTS):
        run_dir = RunDir(path)
        evaluations = run_dir.evaluations()
        assert evaluations and all(isinstance(e, EpisodeResult) for v in evaluations for e in v.result.episodes)
        # What the file holds is what the rows hold (fields added since then take their defaults).
        stored = read_jsonl(run_dir.eval_log)
        assert [_the_fields_of(e.to_json(), row) for e, row in zip(evaluations, stored, strict=True)] == stored
        stored = read_jsonl(run_dir.train_log)
        rows = [EpochRow.from_json(row, str(run_dir.train_log)) for row in stored]
        assert [_the_fields_of(r.to_json(), row) for r, row in zip(rows, stored, strict=True)] == stored
        assert all("loss" in row.metrics for row in rows)
        logs += 1
    assert logs
    with pytest.raises(HarnessError, match="should be int"):
        Evaluation.from_json({"epoch": "1", "step": 3, "success_rate": 0.5}, "a row")


def test_reliance_by_input_round_trips_and_a_damaged_file_is_one_clear_error(tmp_path):
    from harness.runs import InputReliance, KeysShuffled, RunDir

    rows = (KeysShuffled(("rgb",), 1.1, 0.1, (0.0, 0.7)), KeysShuffled(("depth",), 8.2, 0.6, (0.0, 2.2)),
            KeysShuffled(("rgb", "depth"), 11.1, 0.7, (0.0, 2.4)))
    written = InputReliance(150, 6450, 256, 3, "ab" * 32, 0.031, rows, 11.1, "c0ffee", "cpu")
    run = RunDir(tmp_path)
    assert run.input_reliance() is None
    run.reliance_by_input.write_text(json.dumps(written.to_json()))
    read = run.input_reliance()
    assert read == written and read.reliance_on("depth") == 8.2 and read.reliance_on("proprio") is None
    run.reliance_by_input.write_text('{"rows": [{"keys": ["rgb"], "reliance": 1.0}]}')
    with pytest.raises(HarnessError, match="reliance_by_input.json: rows\\[0\\]"):
        run.input_reliance()
    run.reliance_by_input.write_text("{")
    with pytest.raises(HarnessError, match="cannot be read"):
        run.input_reliance()


def test_offline_fit_round_trips_knows_its_record_and_a_damaged_file_is_one_clear_error(tmp_path):
    from types import SimpleNamespace

    from harness.runs import ActionFit, RunDir

    written = ActionFit("2026-12-24T08:00:00", "ab" * 32, "cd" * 32, 256, 256, 0, 0.25, 0.54, 0.23, 0.60, 0.54,
                        "c0ffee", "cpu")
    run = RunDir(tmp_path)
    assert run.action_fit() is None
    run.offline_fit.write_text(json.dumps(written.to_json()))
    assert run.action_fit() == written
    record = SimpleNamespace(finished="2026-12-24T08:00:00", dataset=SimpleNamespace(content_hash="ab" * 32),
                             vision_dataset=SimpleNamespace(content_hash="cd" * 32))
    assert written.of_record(record)
    # a rerun of the seed (another finish), other training demos or no held-out demos: not these weights'
    assert not written.of_record(SimpleNamespace(**{**vars(record), "finished": "2026-12-25T08:00:00"}))
    assert not written.of_record(SimpleNamespace(**{**vars(record), "dataset": SimpleNamespace(content_hash="0")}))
    assert not written.of_record(SimpleNamespace(**{**vars(record), "vision_dataset": None}))
    # a run trained without the vision probe: its fit has training columns alone, and is its record's
    unprobed = dataclasses.replace(written, vision_dataset_hash=None, held_out_windows=None, held_out_policy=None,
                                   held_out_shuffled=None, held_out_mean_action=None)
    run.offline_fit.write_text(json.dumps(unprobed.to_json()))
    assert run.action_fit() == unprobed
    assert unprobed.of_record(SimpleNamespace(**{**vars(record), "vision_dataset": None}))
    assert not unprobed.of_record(record)
    run.offline_fit.write_text('{"windows": 256}')
    with pytest.raises(HarnessError, match="offline_fit.json"):
        run.action_fit()
    run.offline_fit.write_text("[1]")
    with pytest.raises(HarnessError, match="not an offline-fit record"):
        run.action_fit()


def test_restart_removes_every_file_of_the_old_weights(tmp_path, capsys):
    """--restart wipes the old run's record, logs, checkpoint and weights, and its re-evaluations and
    reliance by input too: left there, an export would carry them beside the new record."""
    from harness.budgets import resolve
    from harness.jobs.runner import _prepare_run_dir
    from harness.runs import RunDir

    run = RunDir(tmp_path / "seed_0")
    old = [run.record_path, run.eval_log, run.train_log, run.vision_log, run.checkpoint, run.weights,
           run.eval_weights, run.path / "eval_20_hierarchical_action-false.json", run.reliance_by_input,
           run.offline_fit, run.offline_fit_in("hierarchical_action-false"),
           run.videos / "episode_0.mp4", run.analysis / "spectrum.csv"]
    for path in [*old, run.lock]:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("{}")
    assert _prepare_run_dir(run, resolve("smoke", "metaworld", "dp"), restart=True) is None
    assert [path for path in old if path.exists()] == [] and not run.videos.exists() and not run.analysis.exists()
    assert run.lock.exists()  # held by the process restarting it
    assert "re-evaluations, analyses and videos removed" in capsys.readouterr().out
