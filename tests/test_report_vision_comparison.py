"""`harness report --ci`'s vision comparison: the study's reading rule (a pair compared only where each
image row uses vision; a verdict only from an interval clear of 0.5 and a higher mean on every task),
applied to runs whose scores and reliances are chosen to make each case checkable."""

import pandas as pd
import pytest

from harness.report import intervals, vision_comparison
from harness.report.tables import method_key
from harness.runs import VisionReliance

pytest.importorskip("rliable")


@pytest.fixture(autouse=True)
def fewer_replications(monkeypatch):
    monkeypatch.setattr(intervals, "IMPROVEMENT_REPS", 200)


def _probe(reliance: float) -> list[VisionReliance]:
    return [VisionReliance(epoch=10, step=500, reliance=reliance, reliance_std=0.0, loss_true=0.1,
                           loss_shuffled=0.1 * (1 + reliance), windows=256)]


def _runs(rows: dict[str, dict[str, list[tuple[float, float]]]]) -> pd.DataFrame:
    """policy -> task -> per seed (success %, final reliance)."""
    return pd.DataFrame([{"suite": "metaworld", "task": task, "policy": policy, "budget": "cpu", "note": "",
                          "seed": seed, "success": success, "vision": _probe(reliance)}
                         for policy, tasks in rows.items() for task, seeds in tasks.items()
                         for seed, (success, reliance) in enumerate(seeds)])


def _pair(comparisons, x: str, y: str):
    return next(c for c in comparisons if (c.x, c.y) == (method_key(x, "cpu"), method_key(y, "cpu")))


def test_a_clear_winner_where_both_see_beats_and_a_task_where_one_is_blind_is_left_out():
    runs = _runs({"h3dp": {"a": [(90, 3.0), (95, 2.0), (100, 4.0)], "b": [(80, 2.0), (85, 2.5), (90, 1.5)],
                           "c": [(100, 2.0), (100, 2.0), (100, 2.0)]},
                  "dp": {"a": [(10, 2.0), (20, 1.5), (30, 5.0)], "b": [(0, 1.2), (5, 1.1), (10, 1.3)],
                         # one seed of DP on c acts from proprioception: c says nothing of seeing
                         "c": [(0, 2.0), (0, 0.4), (0, 2.0)]},
                  "dp-blind": {"a": [(0, 0.0), (0, 0.0), (5, 0.0)], "b": [(0, 0.0), (0, 0.0)]}})
    comparisons = vision_comparison.compare_pairs(runs)
    h3dp_dp = _pair(comparisons, "h3dp", "dp")
    assert h3dp_dp.tasks == ("a", "b") and h3dp_dp.runs == (3, 3)
    assert h3dp_dp.left_out == ("c (Y: reliance +0.40 at seed 1)",)
    assert h3dp_dp.means == ((95.0, 20.0), (85.0, 5.0)) and h3dp_dp.improvement[1] > 0.5
    assert h3dp_dp.verdict == "H3DP [ours, cpu] beats DP [ours, cpu]"
    # The blind control is the floor: never asked to see, always Y; with 2 runs on b it keeps its lowest 2
    # seeds on a too (a stratified bootstrap takes as many runs per task), and says so.
    dp_blind = _pair(comparisons, "dp", "dp-blind")
    assert dp_blind.tasks == ("a", "b") and dp_blind.runs == (3, 2) and "seed 2 on a" in dp_blind.left_out[0]
    assert all(c.y.name.startswith("DP (blind") for c in comparisons if "blind" in c.x.label() + c.y.label())


def test_overlapping_rows_are_no_difference_and_one_seed_or_no_vision_is_not_compared():
    runs = _runs({"h3dp": {"a": [(10, 2.0), (30, 2.0), (20, 2.0)], "b": [(5, 2.0)]},
                  "dp": {"a": [(20, 2.0), (10, 2.0), (30, 2.0)], "b": [(50, 2.0)]},
                  "dp_depth": {"a": [(90, 0.2), (95, 0.1), (99, 0.3)]}})
    comparisons = vision_comparison.compare_pairs(runs)
    tied = _pair(comparisons, "h3dp", "dp")
    assert tied.tasks == ("a",) and tied.left_out == ("b (X: 1 run; Y: 1 run)",)
    assert tied.verdict == vision_comparison.NO_DIFFERENCE and tied.improvement[1] < 0.5 < tied.improvement[2]
    # DP (w/ depth) succeeds most but reads nothing: it enters no statement about seeing.
    blind_depth = _pair(comparisons, "h3dp", "dp_depth")
    assert blind_depth.verdict == vision_comparison.NOT_COMPARED and blind_depth.improvement is None
    assert blind_depth.left_out == ("a (Y: reliance +0.20 at seed 0)",)
    table = vision_comparison.comparison_markdown(comparisons, "metaworld")
    assert "| H3DP [ours, cpu] | DP [ours, cpu] | a (3, 3) | 20.0 / 20.0 |" in table
    assert "- H3DP [ours, cpu] (X) vs DP (w/ depth) [ours, cpu] (Y), left out: a (Y: reliance +0.20 at seed 0)" in table


def test_a_higher_interval_without_a_higher_mean_on_every_task_is_no_verdict():
    """Above 0.5 overall, but lower on one task: the rule asks for both."""
    runs = _runs({"h3dp": {"a": [(90, 2.0), (95, 2.0), (100, 2.0)], "b": [(90, 2.0), (95, 2.0), (100, 2.0)],
                           "c": [(40, 2.0), (50, 2.0), (55, 2.0)]},
                  "dp": {"a": [(0, 2.0), (5, 2.0), (10, 2.0)], "b": [(0, 2.0), (5, 2.0), (10, 2.0)],
                         "c": [(45, 2.0), (50, 2.0), (60, 2.0)]}})
    pair = _pair(vision_comparison.compare_pairs(runs), "h3dp", "dp")
    assert pair.improvement[1] > 0.5 and pair.means[2][0] < pair.means[2][1]
    assert pair.verdict == vision_comparison.NO_DIFFERENCE


def test_report_ci_writes_the_comparison_from_committed_records(tmp_path):
    """End to end from the study's committed records: DP and the blind control on peg-insert-side,
    each seed-0 record copied as a second seed, through `harness report --ci`."""
    import json
    from pathlib import Path

    from harness.cli import main
    from tests.helpers import copy_run_as_current_code

    study = Path(__file__).resolve().parent.parent / "results" / "study_x3" / "metaworld" / "peg-insert-side"
    task = tmp_path / "runs" / "metaworld" / "peg-insert-side"
    for policy in ("dp", "dp-blind"):
        for seed in (0, 1):
            destination = task / policy / "cpu_pmask_x3" / f"seed_{seed}"
            copy_run_as_current_code(study / policy / "cpu_pmask_x3" / "seed_0", destination)
            record = json.loads((destination / "run.json").read_text())
            (destination / "run.json").write_text(json.dumps({**record, "seed": seed}))
    assert main(["report", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "out"), "--ci",
                 "--table", "per_task"]) == 0
    table = (tmp_path / "out" / "vision_comparison_metaworld.md").read_text()
    # DP reads its images there (+5.72) and succeeds in 5.0% of its best evaluations, the blind control in 0.
    row = "| DP [ours, cpu_pmask_x3] | DP (blind: proprioception only) [ours, cpu_pmask_x3] | peg-insert-side (2, 2) |"
    assert row + " 5.0 / 0.0 | 1.00 [1.00, 1.00] | DP [ours, cpu_pmask_x3] beats DP (blind" in table
