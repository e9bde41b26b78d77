"""`harness report --ci`: rliable's intervals and probability of improvement over our runs, and the
report's marks on runs of older code. Scores here are chosen to make the statistics checkable."""

import shutil
from pathlib import Path

import pandas as pd
import pytest

from harness.cli import main
from harness.report import intervals
from harness.report.write import _method_of, method_key

pytest.importorskip("rliable")

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(autouse=True)
def fewer_replications(monkeypatch):
    """The production statistics with fewer bootstrap replications, to keep the tests quick."""
    monkeypatch.setattr(intervals, "REPS", 500)
    monkeypatch.setattr(intervals, "IMPROVEMENT_REPS", 200)


def _runs(scores: dict[str, dict[str, list[float]]]) -> pd.DataFrame:
    return pd.DataFrame([{"suite": "metaworld", "task": task, "policy": policy, "budget": "cpu", "note": "",
                          "seed": seed, "success": value}
                         for policy, tasks in scores.items() for task, values in tasks.items()
                         for seed, value in enumerate(values)])


def test_intervals_cover_the_mean_and_separate_clear_winners():
    runs = _runs({"h3dp": {"a": [90, 95, 100], "b": [80, 85, 90]},
                  "dp": {"a": [10, 20, 30], "b": [0, 5, 10]}})
    matrices, tasks = intervals.score_matrices(runs, _method_of)
    assert tasks == ["a", "b"] and [m.name for m in matrices] == ["H3DP", "DP"]
    assert matrices[method_key("h3dp", "cpu")].shape == (3, 2)
    cells, means = intervals.aggregate_table(matrices, tasks)
    h3dp = method_key("h3dp", "cpu")
    assert means.loc[h3dp, "mean"] == pytest.approx(90.0)
    low, high = (float(x) for x in cells.loc[h3dp, "mean"].split("[")[1].rstrip("]").split(","))
    assert low <= 90.0 <= high and high - low > 0
    per_task = intervals.task_intervals(runs, _method_of)
    low, high = per_task[(h3dp, "a")]
    assert 90 <= low <= 95 <= high <= 100
    # Every H3DP run beats every DP run on both tasks: P(H3DP > DP) = 1 with a degenerate interval.
    point, interval = intervals._estimate((matrices[h3dp], matrices[method_key("dp", "cpu")]),
                                          intervals._rliable()[1].probability_of_improvement)
    assert float(point) == 1.0 and interval.ravel().tolist() == [1.0, 1.0]


def test_intervals_are_reproducible_and_one_seed_has_none(tmp_path):
    runs = _runs({"h3dp": {"a": [40, 55, 70]}, "dp": {"a": [35, 50, 45]}})
    first = intervals.aggregate_table(*intervals.score_matrices(runs, _method_of))[0]
    second = intervals.aggregate_table(*intervals.score_matrices(runs, _method_of))[0]
    pd.testing.assert_frame_equal(first, second)
    single = _runs({"h3dp": {"a": [40]}, "dp": {"a": [35]}})
    cells, _ = intervals.aggregate_table(*intervals.score_matrices(single, _method_of))
    assert cells.loc[method_key("dp", "cpu"), "mean"] == "35.0 (n=1)"
    assert intervals.task_intervals(single, _method_of) == {}
    path = intervals.improvement_figure(intervals.score_matrices(runs, _method_of)[0], "metaworld", tmp_path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_only_tasks_and_seeds_every_method_has_enter_the_aggregate():
    runs = _runs({"h3dp": {"a": [50, 60, 70], "b": [10, 20]}, "dp": {"a": [30, 40], "c": [90]}})
    matrices, tasks = intervals.score_matrices(runs, _method_of)
    assert tasks == ["a"]
    assert matrices[method_key("h3dp", "cpu")].tolist() == [[0.5], [0.6], [0.7]]
    assert matrices[method_key("dp", "cpu")].tolist() == [[0.3], [0.4]]


@pytest.mark.sim
def test_report_ci_on_the_committed_records_writes_intervals_and_marks_older_code(tmp_path, capsys):
    """The committed run records regenerate a report from a clean clone; --ci adds the intervals
    table and the figure; a record whose policy files changed since its commit is marked."""
    runs = tmp_path / "runs"
    shutil.copytree(ROOT / "results" / "runs", runs)
    assert main(["report", "--runs", str(runs), "--out", str(tmp_path / "report"), "--ci"]) == 0
    report = tmp_path / "report"
    assert (report / "intervals_metaworld.tex").exists()
    assert (report / "probability_of_improvement_metaworld.png").exists()
    text = (report / "per_task_metaworld.md").read_text()
    from harness.provenance import changed_since
    from harness.runs import finished_records

    for record, _ in finished_records(runs):
        if changed_since(record.code_sha, ("policies",)):
            assert f"older code {record.code_sha[:7]}" in text
