"""`harness report --ci`'s vision comparison: the study's reading rule (a pair compared only where each
image row uses vision, at the study's 3 seeds; a verdict only from an interval clear of 0.5 and a
higher mean on every task, and none where a bootstrap bound is no bound), applied to runs whose scores
and reliances are chosen to make each case checkable."""

import json
from pathlib import Path

import pandas as pd
import pytest

from harness.report import intervals, vision_comparison
from harness.report.tables import method_key
from harness.runs import VisionReliance

pytest.importorskip("rliable")

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(autouse=True)
def fewer_replications(monkeypatch):
    monkeypatch.setattr(intervals, "IMPROVEMENT_REPS", 200)


def _probes(final: float) -> list[VisionReliance]:
    """An early probe that reads its images a lot, then the final weights' (the rule's) reliance."""
    return [VisionReliance(epoch=epoch, step=50 * epoch, reliance=reliance, reliance_std=0.0, loss_true=0.1,
                           loss_shuffled=0.1 * (1 + reliance), windows=256)
            for epoch, reliance in ((5, 9.0), (10, final))]


def _runs(rows: dict[str, dict[str, list[tuple[float, float | None]]]], budget: str = "cpu") -> pd.DataFrame:
    """policy -> task -> per seed (success %, final reliance; None: no probe)."""
    return pd.DataFrame([{"suite": "metaworld", "task": task, "policy": policy, "budget": budget, "note": "",
                          "seed": seed, "success": success, "vision": [] if reliance is None else _probes(reliance)}
                         for policy, tasks in rows.items() for task, seeds in tasks.items()
                         for seed, (success, reliance) in enumerate(seeds)])


def _pair(comparisons, x: str, y: str, budget: str = "cpu"):
    return next(c for c in comparisons if (c.x, c.y) == (method_key(x, budget), method_key(y, budget)))


SEES = 2.0  # a reliance that reads the images


def test_a_clear_winner_where_both_see_beats_and_a_task_where_one_does_not_see_is_left_out():
    runs = _runs({"h3dp": {"a": [(90, 3.0), (95, 2.0), (100, 4.0)], "b": [(80, 2.0), (85, 2.5), (90, 1.5)],
                           "c": [(100, SEES)] * 3},
                  "dp": {"a": [(10, 2.0), (20, 1.5), (30, 5.0)], "b": [(0, 1.2), (5, 1.1), (10, 1.3)],
                         # one seed of DP on c acts from proprioception (its early +9.0 does not count)
                         "c": [(0, SEES), (0, 0.4), (0, SEES)]},
                  "dp-blind": {"a": [(0, 0.0), (0, 0.0), (5, 0.0), (0, 0.0)], "b": [(0, 0.0)] * 3}})
    comparisons = vision_comparison.compare_pairs(runs)
    h3dp_dp = _pair(comparisons, "h3dp", "dp")
    assert h3dp_dp.tasks == ("a", "b") and h3dp_dp.runs == (3, 3) and not h3dp_dp.too_few
    assert h3dp_dp.left_out == ("c (Y: reliance +0.40 at seed 1)",)
    assert h3dp_dp.means == ((95.0, 20.0), (85.0, 5.0)) and h3dp_dp.improvement[1] > 0.5
    assert h3dp_dp.verdict == "H3DP [ours, cpu] beats DP [ours, cpu]"
    # The blind control is the floor: never asked to see, always Y; with 3 runs on b it keeps its lowest
    # 3 seeds on a too (a stratified bootstrap takes as many runs per task), and says which it drops.
    dp_blind = _pair(comparisons, "dp", "dp-blind")
    assert dp_blind.tasks == ("a", "b") and dp_blind.runs == (3, 3)
    assert dp_blind.left_out == ("a (Y: seed 3 not scored, as many runs as on b: 3)",)
    assert all(c.y.name.startswith("DP (blind") for c in comparisons if "blind" in c.x.label() + c.y.label())


def test_the_converse_verdict_needs_the_higher_mean_on_every_task_too():
    below = {"a": [(0, SEES), (5, SEES), (10, SEES)], "b": [(0, SEES), (5, SEES), (10, SEES)]}
    above = {"a": [(90, SEES), (95, SEES), (100, SEES)], "b": [(90, SEES), (95, SEES), (100, SEES)]}
    assert _pair(vision_comparison.compare_pairs(_runs({"h3dp": below, "dp": above})), "h3dp", "dp").verdict == \
        "DP [ours, cpu] beats H3DP [ours, cpu]"
    # Below 0.5 over all, but H3DP the higher on a third task: the rule asks for every task.
    third = {"c": [(60, SEES), (65, SEES), (70, SEES)]}
    mixed = _pair(vision_comparison.compare_pairs(
        _runs({"h3dp": {**below, **third}, "dp": {**above, "c": [(50, SEES), (55, SEES), (60, SEES)]}})), "h3dp", "dp")
    assert mixed.improvement[2] < 0.5 and mixed.verdict == vision_comparison.NO_DIFFERENCE
    # ... and likewise for X: above 0.5 over all, but lower on one task.
    high = _pair(vision_comparison.compare_pairs(
        _runs({"h3dp": {**above, "c": [(40, SEES), (50, SEES), (55, SEES)]},
               "dp": {**below, "c": [(45, SEES), (50, SEES), (60, SEES)]}})), "h3dp", "dp")
    assert high.improvement[1] > 0.5 and high.verdict == vision_comparison.NO_DIFFERENCE


def test_overlapping_rows_are_no_difference_and_too_few_runs_or_no_vision_get_no_verdict():
    runs = _runs({"h3dp": {"a": [(10, SEES), (30, SEES), (20, SEES)], "b": [(5, SEES)] * 2,
                           "c": [(10, SEES), (20, SEES), (30, SEES)], "d": [(50, SEES)] * 3},
                  "dp": {"a": [(20, SEES), (10, SEES), (30, SEES)], "b": [(50, SEES)] * 2,
                         "c": [(20, SEES), (30, SEES), (10, SEES)], "d": [(40, SEES)] * 2 + [(30, None)]},
                  "dp_depth": {"a": [(90, 0.2), (95, 0.1), (99, 0.3)], "c": [(90, 1.0)] * 3}})
    comparisons = vision_comparison.compare_pairs(runs)
    tied = _pair(comparisons, "h3dp", "dp")
    assert tied.tasks == ("a", "c")
    assert tied.left_out == ("b (X: 2 runs; Y: 2 runs)", "d (Y: no reliance measured at seed 2)")
    assert tied.verdict == vision_comparison.NO_DIFFERENCE and tied.improvement[1] < 0.5 < tied.improvement[2]
    # DP (w/ depth) succeeds most but reads little: a reliance of exactly +1.0 uses vision, below does not;
    # on c alone (3 runs on one task) a bootstrap bound is no bound: no verdict, however clear it looks.
    depth = _pair(comparisons, "h3dp", "dp_depth")
    assert depth.tasks == ("c",) and depth.left_out == ("a (Y: reliance +0.20 at seed 0)",)
    assert depth.too_few and depth.improvement[:2] == (0.0, 0.0) and depth.verdict == vision_comparison.TOO_FEW
    table = vision_comparison.comparison_markdown(comparisons, "metaworld")
    assert "| H3DP [ours, cpu] | DP [ours, cpu] | a, c | 3, 3 | 20.0 / 20.0; 20.0 / 20.0 |" in table
    assert "- H3DP [ours, cpu] (X) vs DP (w/ depth) [ours, cpu] (Y), left out: a (Y: reliance +0.20 at seed 0)" in table


def test_rows_at_two_budgets_and_two_controls_are_not_paired():
    runs = pd.concat([_runs({"dp": {"a": [(10, SEES)] * 3}, "dp-blind": {"a": [(0, 0.0)] * 3}}, "cpu"),
                      _runs({"dp": {"a": [(90, SEES)] * 3}, "dp-blind": {"a": [(50, 0.0)] * 3}}, "long")],
                     ignore_index=True)
    pairs = {(c.x.label(), c.y.label()) for c in vision_comparison.compare_pairs(runs)}
    assert pairs == {("DP [ours, cpu]", "DP (blind: proprioception only) [ours, cpu]"),
                     ("DP [ours, long]", "DP (blind: proprioception only) [ours, long]")}


def test_report_ci_writes_the_comparison_from_committed_records(tmp_path):
    """End to end from the study's committed records on its two tasks: the blind control's three real
    seeds on each, DP's seed 0 copied as seeds 0-2 (plumbing, not replication), through
    `harness report --ci`."""
    from harness.cli import main
    from tests.helpers import copy_run_as_current_code

    study = ROOT / "results" / "study_x3" / "metaworld"
    runs = tmp_path / "runs" / "metaworld"
    for task in ("peg-insert-side", "shelf-place"):
        for seed in (0, 1, 2):
            blind = f"dp-blind/cpu_pmask_x3/seed_{seed}"
            copy_run_as_current_code(study / task / blind, runs / task / blind)
            destination = runs / task / "dp" / "cpu_pmask_x3" / f"seed_{seed}"
            copy_run_as_current_code(study / task / "dp" / "cpu_pmask_x3" / "seed_0", destination)
            record = json.loads((destination / "run.json").read_text())
            (destination / "run.json").write_text(json.dumps({**record, "seed": seed}))
    assert main(["report", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "out"), "--ci",
                 "--table", "per_task"]) == 0
    table = (tmp_path / "out" / "vision_comparison_metaworld.md").read_text()
    # DP reads its images on both (+5.72, +7.44) and succeeds in 5.0% on each; the blind control in
    # 0.0/1.0/0.0 and 4.0/4.0/8.0: above it on one task, not the other.
    row = ("| DP [ours, cpu_pmask_x3] | DP (blind: proprioception only) [ours, cpu_pmask_x3] | "
           "peg-insert-side, shelf-place | 3, 3 | 5.0 / 0.3; 5.0 / 5.3 |")
    assert row in table and table.count("|\n") == 3 and "| no difference detectable |" in table


def test_too_few_runs_counts_runs_and_tasks_not_ties():
    """3 runs on one task: a draw repeating one run everywhere has a chance of 1/27 > 2.5%; on two
    tasks 1/729. Two runs on one task or two, 1/4 and 1/16; on three, 1/64 < 2.5%."""
    assert vision_comparison.too_few_runs(3, 1) and not vision_comparison.too_few_runs(3, 2)
    assert vision_comparison.too_few_runs(2, 2) and not vision_comparison.too_few_runs(2, 3)


def test_the_rules_simulated_studies_reach_the_production_verdicts():
    """scripts/reading_rule_power.py: a gap no seed could hide is found either way round, through
    the production comparison."""
    import numpy as np

    from scripts import reading_rule_power

    rng = np.random.default_rng(0)
    assert reading_rule_power.one_study(rng, 0.95, 0.0) == "X" and reading_rule_power.one_study(rng, 0.0, 0.95) == "Y"
    assert 0 <= reading_rule_power.top_k_score(rng, 0.3) <= 100
