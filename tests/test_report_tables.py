"""The paper's tables as report targets: rows filled from our runs, the paper's numbers beside them,
"—" where no run, and `Δ paper` computed on the tasks both have."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from harness.errors import HarnessError
from harness.report import tables
from harness.report.comparisons import COMPARISONS
from harness.report.write import write_report


def aggregated(rows):
    return pd.DataFrame([{"note": "", "success_std": np.nan, **row} for row in rows])


def by_label(table: pd.DataFrame) -> pd.DataFrame:
    """Rows are keyed by RowKey; the labels they render to are what a reader sees."""
    return table.rename(index=tables.row_label)


def test_comparison_rows_come_from_runs_and_the_paper_with_dashes_where_missing():
    ours = aggregated([{"policy": "dp3", "budget": "cpu", "task": "push", "success_mean": 90.0},
                       {"policy": "dp3", "budget": "cpu", "task": "button-press-topdown", "success_mean": 80.0}])
    keyed_cells, keyed_means = tables.comparison_table(COMPARISONS["dp3_segmentation"], ours)
    assert keyed_cells.index[0] == tables.RowKey("DP3", "ours", "cpu") and keyed_cells.index[2].paper() == \
        tables.RowKey("DP3", "paper")
    cells, means = by_label(keyed_cells), by_label(keyed_means)
    assert list(cells.index) == ["DP3 [ours, cpu]", "DP3 (w/o ideal segmentation) [ours, cpu]", "DP3 (paper)",
                                 "DP3 (w/o ideal segmentation) (paper)"]
    assert list(cells.columns[:6]) == ["push", "shelf-place", "stick-pull", "soccer", "bin-picking", "pick-place-wall"]
    assert cells.loc["DP3 [ours, cpu]", "push"] == "90.0" and cells.loc["DP3 [ours, cpu]", "soccer"] == "—"
    assert (cells.loc["DP3 (w/o ideal segmentation) [ours, cpu]"] == "—").all()  # never run: a row of dashes
    assert cells.loc["DP3 (paper)", "push"] == "96.0" and cells.loc["DP3 (paper)", "button-press-topdown"] == "—"
    assert means.loc["DP3 [ours, cpu]", "Average"] == 85.0
    delta = by_label(tables.with_paper_delta(keyed_cells, keyed_means))["Δ paper"]
    assert delta["DP3 [ours, cpu]"] == "-6.0"  # push only: 90 - 96
    assert delta["DP3 (w/o ideal segmentation) [ours, cpu]"] == "—" and delta["DP3 (paper)"] == "—"


def test_a_task_with_seeds_of_current_and_older_code_shows_the_current_codes():
    """Seeds of one method on one task can come from two code versions (a study resumed after a policy
    change): the row shows the current code's and keeps the note of the older code it still shows."""
    older = {"policy": "dp3", "budget": "cpu", "note": "older code abc"}
    ours = aggregated([{**older, "task": "push", "success_mean": 50.0},
                       {"policy": "dp3", "budget": "cpu", "task": "push", "success_mean": 90.0},
                       {**older, "task": "soccer", "success_mean": 70.0}])
    cells, _ = tables.comparison_table(COMPARISONS["dp3_segmentation"], ours)
    assert cells.index[0].note == "older code abc"
    assert cells.iloc[0]["push"] == "90.0" and cells.iloc[0]["soccer"] == "70.0"


def test_ablation_rows_use_the_papers_printed_average():
    cells, means = map(by_label, tables.comparison_table(COMPARISONS["ablation_components"],
                                                         aggregated([]).reindex(columns=["policy", "budget", "note",
                                                                                         "task", "success_mean",
                                                                                         "success_std"])))
    assert means.loc["H3DP (paper)", "Average"] == 59.6
    assert cells.loc["w/o depth layering (paper)", "soccer"] == "59.0"


def test_inference_table_ratios_and_paper_columns():
    bench = pd.DataFrame([{"policy": "h3dp", "mode": "sync", "fps": 10.0, "inference_ms": 50.0, "env_step_ms": 10.0},
                          {"policy": "h3dp", "mode": "async", "fps": 18.0, "inference_ms": 52.0, "env_step_ms": 10.0},
                          {"policy": "dp", "mode": "sync", "fps": 12.0, "inference_ms": 40.0, "env_step_ms": 10.0},
                          {"policy": "dp", "mode": "async", "fps": 20.0, "inference_ms": 41.0, "env_step_ms": 10.0}])
    cells, _ = tables.inference_table(bench)
    assert cells.loc["H3DP", "async / sync"] == "1.80x" and cells.loc["H3DP", "env only FPS [ours]"] == "100.0"
    assert cells.loc["H3DP", "FPS real async (paper)"] == "24.2" and cells.loc["DP", "FPS sim (paper)"] == "11.1"


def test_unknown_table_is_a_clear_error(tmp_path):
    with pytest.raises(HarnessError, match="unknown table"):
        write_report(tmp_path, tmp_path / "out", ["nope"])


def test_summary_average_is_table_1s_aggregation_over_groups():
    from harness.report.aggregate import summary_table

    rows = [("medium", "basketball", 100.0), ("medium", "sweep", 80.0), ("medium", "hammer", 90.0),
            ("hard", "push", 40.0)]
    long = pd.DataFrame([{"suite": "metaworld", "group": g, "task": t, "policy": "h3dp", "budget": "cpu",
                          "method": tables.RowKey("H3DP", "ours", "cpu"), "source": "ours", "success_mean": s,
                          "current_code": True}
                         for g, t, s in rows])
    cells, means = summary_table(long)
    key = tables.RowKey("H3DP", "ours", "cpu")
    # groups: medium 90, hard 40 -> 65 ± 35.4 (ddof 1); a mean over the 4 tasks would give 77.5 ± 22.8
    assert means.loc[key, "Average (4)"] == pytest.approx(65.0)
    assert cells.loc[key, "Average (4)"] == "65.0 ± 35.4"


def test_a_row_of_older_code_does_not_narrow_the_tasks_the_current_rows_average():
    from harness.report.aggregate import summary_table

    def row(policy, name, task, success, current=True, note=""):
        return {"suite": "metaworld", "group": "medium", "task": task, "policy": policy, "budget": "cpu",
                "method": tables.RowKey(name, "ours", "cpu", note), "source": "ours", "success_mean": success,
                "current_code": current}

    long = pd.DataFrame([row("h3dp", "H3DP", "sweep", 80.0), row("h3dp", "H3DP", "hammer", 60.0),
                         row("dp", "DP", "sweep", 50.0), row("dp", "DP", "hammer", 30.0),
                         row("dp3", "DP3", "sweep", 90.0, current=False, note="older code abc1234")])
    cells, means = summary_table(long)
    assert means.loc[tables.RowKey("H3DP", "ours", "cpu"), "Average (2)"] == pytest.approx(70.0)
    assert cells.loc[tables.RowKey("DP3", "ours", "cpu", "older code abc1234"), "Average (2)"] == "—"


def test_the_cost_table_sums_each_rows_runs_and_says_which_it_could_not_measure():
    from harness.report.aggregate import cost_table
    from harness.report.load import run_cost
    from harness.runs import RunTimings

    class Record:
        def __init__(self, timings, resumed, finished="2026-12-18T10:20:00+00:00", overlap=False):
            self.timings, self.resumed_at_epochs = timings, [5] if resumed else []
            self.started, self.finished = "2026-12-18T10:00:00+00:00", finished
            self.config = SimpleNamespace(eval=SimpleNamespace(overlap=overlap))

    whole = RunTimings(1800.0, 100, 0.0, True, 3000.0, work_seconds=1500.0, work_cpu_seconds=2900.0)
    old_once = RunTimings(1200.0, 100, 0.0, True)  # older than the CPU and work fields, never resumed
    assert run_cost(Record(whole, resumed=True)) == {"wall_seconds": 1500.0, "cpu_seconds": 2900.0}
    # Evaluations beside the epochs (`eval.overlap`): the summed work counts them twice. The work's own wall
    # clock stands where recorded; in a record older than it, the one session's time, else nothing.
    beside = RunTimings(1200.0, 100, 0.0, True, 3000.0, work_seconds=1500.0, work_cpu_seconds=2900.0)
    clocked = dataclasses.replace(beside, work_wall_seconds=950.0)
    assert run_cost(Record(clocked, resumed=True, overlap=True))["wall_seconds"] == 950.0
    assert run_cost(Record(beside, resumed=False, overlap=True)) == {"wall_seconds": 1200.0, "cpu_seconds": 2900.0}
    assert np.isnan(run_cost(Record(beside, resumed=True, overlap=True))["wall_seconds"])
    assert run_cost(Record(old_once, resumed=False))["wall_seconds"] == 1200.0
    assert all(np.isnan(v) for v in run_cost(Record(old_once, resumed=True)).values())  # its first session is unknown
    # A record from before `resumed_at_epochs` names no resume: its start and finish tell.
    assert np.isnan(run_cost(Record(old_once, resumed=False, finished="2026-12-19T10:00:00+00:00"))["wall_seconds"])
    assert RunTimings.work_of([1.0, 2.0]) == 3.0
    assert RunTimings.work_of([1.0, None]) is None  # a row older than the field
    runs = pd.DataFrame([{"suite": "metaworld", "policy": "dp", "budget": "cpu", "note": "", **run_cost(r)}
                         for r in (Record(whole, True), Record(old_once, False), Record(old_once, True))])
    row = by_label(cost_table(runs, "metaworld")).loc["DP [ours, cpu]"]
    assert row.to_dict() == {"runs": "3", "wall (h)": "0.75 (2 of 3 runs measured)", "wall per run (min)": "22.5",
                             "CPU (h)": "0.81 (1 of 3 runs measured)", "CPU per run (min)": "48.3"}


def test_the_expert_table_names_each_expert_and_reads_csvs_written_before_it_did():
    measured = pd.DataFrame([{"group": "adroit", "task": "door", "expert": "PPO, 1.40 M steps, 2.0 MB", "attempts": 200,
                              "ours_%": 93.5, "seconds": 60.0}])
    older = pd.DataFrame([{"group": "Medium", "task": "basketball", "attempts": 200, "ours_%": 99.0, "seconds": 9.0}])
    cells, means = tables.expert_table({"adroit": measured, "metaworld": older})
    assert list(cells.columns) == ["expert", "attempts", "ours", "paper", "Δ"]
    assert cells.loc["adroit: door"].tolist() == ["PPO, 1.40 M steps, 2.0 MB", "200", "93.5", "100.0", "-6.5"]
    assert cells.loc["metaworld Medium: basketball", "expert"] == ""
    assert means.loc["mean", "ours"] == pytest.approx((93.5 + 99.0) / 2)


def test_a_paper_method_keeps_its_colour_whichever_methods_are_drawn_beside_it():
    from harness.report.figures import method_styles

    dp, h3dp = tables.method_key("dp", "cpu"), tables.method_key("h3dp", "cpu")
    blind, stage = tables.method_key("dp-blind", "cpu"), tables.method_key("h3dp-stage-condition", "cpu")
    alone, beside = method_styles([dp]), method_styles([h3dp, dp, blind, stage])
    assert alone[dp.label()]["color"] == beside[dp.label()]["color"] != beside[h3dp.label()]["color"]
    assert len({style["color"] for style in beside.values()}) == 4  # variants take colours of their own
    # ... and keep them whatever is drawn beside them (their place in variants.yaml)
    assert method_styles([stage])[stage.label()]["color"] == beside[stage.label()]["color"]
    assert method_styles([blind, h3dp])[blind.label()]["color"] == beside[blind.label()]["color"]
    assert len({(style["marker"], style["ls"]) for style in beside.values()}) == 4


def test_a_many_task_study_s_figures_wrap_into_rows_and_its_vision_tables_run_a_row_per_task(tmp_path):
    """The committed `cpu_pmask_x3` records span nine Meta-World tasks: each figure wraps its panels
    into rows of at most four (one row of nine made the success-by-layout figure 12x as wide as high),
    and the tables with a few measures per task have a row per (task, method) (a column per task and
    measure made the offline fit 41 columns wide), the best cell bold within its task. Every LaTeX
    table and caption escapes its underscores and tildes (an unescaped one stopped pdflatex), and they
    compile."""
    import json
    import re
    import shutil
    import subprocess
    from pathlib import Path

    from matplotlib.image import imread

    study = Path(__file__).resolve().parent.parent / "results" / "study_x3"
    assert len(list((study / "metaworld").iterdir())) >= 9
    write_report(study, tmp_path)
    for name in ("success_by_layout_metaworld.png", "learning_curves_metaworld.png"):
        height, width = imread(tmp_path / name).shape[:2]
        assert width / height < 2.5, (name, width, height)
    heads = {"vision": "| task | method | reliance | success (%) | by stage (1 = coarsest) |",
             "vision_inputs": "| task | method | rgb | depth | point_cloud_ideal | proprio |",
             "offline_fit": "| task | method | training | mean action (training) | unseen | unseen, images shuffled "
                            "| mean action (unseen) |"}
    for name, head in heads.items():
        lines = (tmp_path / f"{name}_metaworld.md").read_text().splitlines()
        assert lines[0] == head, (name, lines[0])
        tasks = [line.split(" | ")[0].removeprefix("| ") for line in lines[2:]]
        assert tasks == sorted(tasks, key=tasks.index) and {"peg-insert-side", "shelf-place"} <= set(tasks)
    # reliance at each evaluation epoch: when each method began to read its images
    curve = (tmp_path / "reliance_by_epoch_metaworld.md").read_text()
    assert curve.startswith("| task | method | seeds | steps per epoch | epoch 0 | epoch 15 |")
    # DP's three seeds there are complete, so this row stays as the study adds runs
    assert ("| peg-insert-side | DP [ours, cpu_pmask_x3] | 3 | 51 |"
            + " +0.00 ± 0.00 | +0.00 ± 0.00 | +0.07 ± 0.08 |") in curve
    assert ("| peg-insert-side | DP (blind: proprioception only) [ours, cpu_pmask_x3] | 3 | 51 |"
            + " +0.00 ± 0.00 |" * 11) in curve
    # a seed probed at fewer epochs (cut off, or another schedule) is counted where it was
    from harness.report.load import load_runs
    from harness.report.tables import method_key
    from harness.report.vision import reliance_by_epoch_table

    runs = load_runs(study)
    blind = runs[(runs.task == "peg-insert-side") & (runs.policy == "dp-blind")].index
    runs.at[blind[0], "vision"] = [p for p in runs.at[blind[0], "vision"] if p.epoch <= 30]
    cells, means = reliance_by_epoch_table(runs, "metaworld", method_key)
    row = cells.loc[("peg-insert-side", method_key("dp-blind", "cpu_pmask_x3"))]
    assert list(row[["epoch 30", "epoch 45"]]) == ["+0.00 ± 0.00", "+0.00 ± 0.00 (n=2)"] and means.isna().all().all()
    # every run behind those rows, a line each, with its folder
    runs = (tmp_path / "runs_metaworld.md").read_text().split("\n\n")[0].splitlines()[2:]
    assert len(runs) == len(list(study.glob("metaworld/*/*/*/seed_*/run.json")))
    assert ("| peg-insert-side | DP3 [ours, cpu_pmask_x3] | 0 | 88.0 | 10 | +8.259 | 0.039 / 0.082 | — | 136.5 "
            "| 4a1a45d | metaworld/peg-insert-side/dp3/cpu_pmask_x3/seed_0 |") in runs
    blind = ("| peg-insert-side | DP (blind: proprioception only) [ours, cpu_pmask_x3] | +0.000 ± 0.000 (n=3) | 0.3 "
             "| — |")
    # H3DP's stages: under Eq. 5 its coarsest stage reads nothing, trained per stage every stage reads
    stages = {line.split(" | ")[1]: line.split(" | ")[-1].rstrip(" |") for line in
              (tmp_path / "vision_metaworld.md").read_text().splitlines() if line.startswith("| peg-insert-side |")}
    assert stages["H3DP [ours, cpu_pmask_x3]"].startswith("+0.00 / ")
    # its stage-1 cell is the mean over its seeds' last probes, so it is checked against the records
    # themselves (it moves as the study adds seeds), and it reads: above +1.0
    stage_1 = [json.loads(path.read_text().splitlines()[-1])["reliance_by_stage"][0] for path in
               study.glob("metaworld/peg-insert-side/h3dp-stage-condition/cpu_pmask_x3/seed_*/vision.jsonl")]
    cell = stages["H3DP (train condition: stage) [ours, cpu_pmask_x3]"].split(" / ")[0]
    assert len(stage_1) >= 2 and cell == f"{sum(stage_1) / len(stage_1):+.2f}" and float(cell) > 1.0, (cell, stage_1)
    assert blind in (tmp_path / "vision_metaworld.md").read_text()
    latex = (tmp_path / "vision_metaworld.tex").read_text()
    # bold per task: the highest reliance on peg-insert-side and on shelf-place, both H3DP's
    assert "peg-insert-side & H3DP [ours, cpu\\_pmask\\_x3] & \\bfseries +" in latex
    assert "shelf-place & H3DP [ours, cpu\\_pmask\\_x3] & \\bfseries +" in latex
    for tex in tmp_path.glob("*.tex"):
        text = re.sub(r"\\label\{[^}]*\}|\\input\{[^}]*\}", "", tex.read_text())
        assert not re.search(r"(?<!\\)[_~]", text), (tex.name, re.search(r".{40}(?<!\\)[_~].{40}", text))
    if shutil.which("pdflatex") is None:
        pytest.skip("pdflatex not installed (scripts/setup.sh installs it)")
    compiled = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "tables.tex"], cwd=tmp_path,
                              capture_output=True, text=True, timeout=120)
    assert compiled.returncode == 0, compiled.stdout[-2000:]


def test_success_panels_share_one_axis_fitted_to_the_highest_curve():
    """A study at a few percent drawn on 0-100% is flat lines at the bottom: the axis ends at the
    next 10% above the highest mean + std, between 10% and 100%."""
    from harness.report.figures import success_axis_top

    assert [success_axis_top(h) for h in (0.0, 4.0, 9.0, 12.5, 25.0, 95.0, 100.0)] == [10, 10, 10, 20, 30, 100, 100]


def test_a_reliance_by_input_not_of_the_records_weights_is_left_out_with_a_warning(tmp_path, capsys):
    """The report tables reliance by input only where the file belongs to the record beside it (its
    held-out demos' hash, training's last probe); a stale or damaged one is said and left out, as an
    unreadable record is, and the report goes on."""
    import json
    import shutil
    from pathlib import Path

    from harness.report.load import load_runs

    study = Path(__file__).resolve().parent.parent / "results" / "study_x3"
    relative = Path("metaworld/peg-insert-side/dp/cpu_pmask_x3/seed_0")
    run = tmp_path / relative
    shutil.copytree(study / relative, run)
    assert load_runs(tmp_path).inputs.iloc[0].reliance_on("rgb") > 1.0  # the committed one is this record's
    stale = json.loads((run / "reliance_by_input.json").read_text())
    (run / "reliance_by_input.json").write_text(json.dumps({**stale, "recorded_reliance": 0.5}))
    capsys.readouterr()
    assert load_runs(tmp_path).inputs.iloc[0] is None
    assert "is not of this record's weights" in capsys.readouterr().out
    (run / "reliance_by_input.json").write_text("{")
    assert load_runs(tmp_path).inputs.iloc[0] is None
    out = capsys.readouterr().out
    assert "reliance by input left out" in out and "cannot be read" in out


def test_the_offline_fit_table_holds_only_fits_of_the_records_weights(tmp_path, capsys):
    """`offline_fit_<suite>` tables a run's `harness analyze fit` only where the file is of the record
    beside it (its demos, its training's finish); no cell is marked best (lower errs less, but the
    shuffled column's larger error is the policy reading its images); a stale or damaged file is said
    and left out, and the report goes on."""
    import json
    import shutil
    from pathlib import Path

    from harness.report.load import load_runs
    from harness.report.write import write_report
    from harness.runs import ActionFit, RunDir

    study = Path(__file__).resolve().parent.parent / "results" / "study_x3"
    relative = Path("metaworld/peg-insert-side/dp/cpu_pmask_x3/seed_0")
    run = RunDir(tmp_path / relative)
    shutil.copytree(study / relative, run.path)
    beside = Path("metaworld/peg-insert-side/dp_depth/cpu_pmask_x3/seed_0")  # with its committed fit
    shutil.copytree(study / beside, tmp_path / beside)
    record = run.record()
    fit = ActionFit(record.finished, record.dataset.content_hash, record.vision_dataset.content_hash, 256, 256, 0,
                    0.267, 0.541, 0.245, 0.533, 0.542, "c0ffee", "cpu")
    run.offline_fit.write_text(json.dumps(fit.to_json()))

    def dp_fit():
        runs = load_runs(tmp_path)
        return runs[runs.policy == "dp"].fit.iloc[0]

    assert dp_fit() == fit
    write_report(tmp_path, tmp_path / "report", ["per_task"])
    table = (tmp_path / "report" / "offline_fit_metaworld.md").read_text()
    assert "| unseen, images shuffled |" in table.splitlines()[0]
    assert ("| peg-insert-side | DP [ours, cpu_pmask_x3] | 0.267 (n=1) | 0.541 (n=1) | 0.245 (n=1) | 0.533 (n=1) "
            "| 0.542 (n=1) |") in table
    assert "| peg-insert-side | DP (w/ depth) [ours, cpu_pmask_x3] | 0.275 (n=1) |" in table
    tex = (tmp_path / "report" / "offline_fit_metaworld.tex").read_text()
    assert "0.267" in tex and "bfseries" not in tex  # and the vision table beside it, of the same two rows, does bold
    assert "bfseries" in (tmp_path / "report" / "vision_metaworld.tex").read_text()
    run.offline_fit.write_text(json.dumps({**fit.to_json(), "record_finished": "2020-01-01T00:00:00"}))
    capsys.readouterr()
    assert dp_fit() is None
    assert "offline fit left out" in capsys.readouterr().out
    run.offline_fit.write_text("{")
    assert dp_fit() is None
    assert "cannot be read" in capsys.readouterr().out


def test_a_table_of_task_and_method_rows_bolds_the_best_within_each_task_and_source():
    """Bold marks the best of two or more numbers in a (source, task) block: a tie bolds both, a row
    alone on its task or in its source is not "best", a column with no number has no mark; the task
    is written on every row."""
    from harness.report.latex import labelled, styled_latex

    dp, h3dp, paper = tables.method_key("dp", "cpu"), tables.method_key("h3dp", "cpu"), tables.RowKey("DP", "paper")
    index = pd.MultiIndex.from_tuples([("push", h3dp), ("push", dp), ("push", paper), ("soccer", dp)],
                                      names=["task", "method"])
    means = pd.DataFrame({"reliance": [2.0, 2.0, 9.0, 5.0], "fit": [np.nan] * 4}, index=index)
    cells = means.map(lambda v: "—" if np.isnan(v) else f"{v:.1f}")
    latex = styled_latex(cells, means, "caption", "tab:x")
    assert "push & H3DP [ours, cpu] & \\bfseries 2.0 & — \\\\" in latex.replace("---", "—")
    assert "push & DP [ours, cpu] & \\bfseries 2.0 &" in latex
    assert "push & DP (paper) & 9.0 &" in latex and "soccer & DP [ours, cpu] & 5.0 &" in latex
    assert latex.count("bfseries") == 2 and "{llcc}" in latex
    assert list(labelled(cells).columns) == ["task", "method", "reliance", "fit"]
    with pytest.raises(ValueError, match="3 levels"):
        styled_latex(cells.set_index(pd.Index(["a"] * 4), append=True), means, "caption", "tab:x")


def test_the_run_list_says_dash_for_what_a_run_did_not_measure():
    """`runs_<suite>.md` has a line per run, seeds in order within a method, and "—" where a run has
    no probe, no offline fit, a fit without held-out windows (trained without the probe) or no cost."""
    from pathlib import Path

    from harness.report.vision import run_table
    from harness.runs import ActionFit, VisionReliance

    probed = ActionFit("2026-12-24T08:00:00", "ab", "cd", 256, 256, 0, 0.2, 0.5, 0.25, 0.5, 0.5, "c0ffee", "cpu")
    unprobed = dataclasses.replace(probed, vision_dataset_hash=None, held_out_windows=None, held_out_policy=None,
                                   held_out_shuffled=None, held_out_mean_action=None)
    probe = VisionReliance(epoch=10, step=100, reliance=1.5, reliance_std=0.1, loss_true=0.1, loss_shuffled=0.25,
                           windows=8)
    base = {"suite": "metaworld", "task": "push", "policy": "dp", "budget": "cpu", "note": "", "success": 12.0,
            "evaluations": [SimpleNamespace(epoch=0), SimpleNamespace(epoch=10)], "code_sha": "4a1a45d"}
    runs = pd.DataFrame([
        {**base, "seed": 1, "vision": [], "fit": unprobed, "wall_seconds": np.nan, "cpu_seconds": np.nan,
         "path": "/r/metaworld/push/dp/cpu/seed_1"},
        {**base, "seed": 0, "vision": [probe], "fit": probed, "wall_seconds": 600.0, "cpu_seconds": 540.0,
         "path": "/r/metaworld/push/dp/cpu/seed_0"},
        {**base, "seed": 0, "policy": "dp-blind", "vision": [], "fit": None, "wall_seconds": 60.0,
         "cpu_seconds": 60.0, "path": "/r/metaworld/push/dp-blind/cpu/seed_0"}])
    table = run_table(runs, "metaworld", tables.method_key, Path("/r"))
    assert list(table.seed) == [0, 1, 0] and table.method.iloc[2].startswith("DP (blind")
    assert list(table.iloc[0, 4:]) == [1, "+1.500", "0.200 / 0.250", "10.0", "9.0", "4a1a45d",
                                       "metaworld/push/dp/cpu/seed_0"]
    assert list(table.iloc[1, 5:9]) == ["—", "0.200 / —", "—", "—"]
    assert table.iloc[2]["offline fit: training / unseen"] == "—"
