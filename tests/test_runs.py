"""The typed run record: its JSON form round-trips, and the committed records read as RunRecords."""

import json
from pathlib import Path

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
