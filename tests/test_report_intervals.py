"""`harness report --ci`: rliable's intervals and probability of improvement over our runs, and the
report's marks on runs of older code. Scores here are chosen to make the statistics checkable."""

import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from harness.cli import main
from harness.report import intervals
from harness.report.tables import method_key, method_of
from tests.helpers import copy_run_as_current_code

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
    scores = intervals.score_matrices(runs, method_of)
    matrices, tasks = scores.matrices, scores.tasks
    assert tasks == ["a", "b"] and [m.name for m in matrices] == ["H3DP", "DP"] and not scores.left_out
    h3dp, dp = method_key("h3dp", "cpu"), method_key("dp", "cpu")
    assert matrices[h3dp].shape == (3, 2)
    cells, means = intervals.aggregate_table(matrices, tasks)
    assert means.loc[h3dp, "mean"] == pytest.approx(90.0)
    low, high = (float(x) for x in cells.loc[h3dp, "mean"].split("[")[1].rstrip("]").split(","))
    assert low <= 90.0 <= high and high - low > 0
    # Every H3DP run beats every DP run on both tasks: P(H3DP > DP) = 1 with a degenerate interval.
    point, interval = intervals._estimate((matrices[h3dp], matrices[dp]),
                                          intervals._rliable()[1].probability_of_improvement)
    assert float(point) == 1.0 and interval.ravel().tolist() == [1.0, 1.0]


def test_intervals_are_reproducible_and_leave_the_callers_generator_alone(tmp_path):
    """rliable 1.2 bootstraps from numpy's global generator: the report seeds it, and gives it back."""
    rng = np.random.default_rng(1)
    runs = _runs({"h3dp": {t: list(rng.uniform(20, 90, 5)) for t in "abc"},
                  "dp": {t: list(rng.uniform(10, 80, 5)) for t in "abc"}})
    np.random.seed(123)
    expected_draw = np.random.rand()
    np.random.seed(123)
    scores = intervals.score_matrices(runs, method_of)
    first = intervals.aggregate_table(scores.matrices, scores.tasks)[0]
    assert np.random.rand() == expected_draw
    second = intervals.aggregate_table(scores.matrices, scores.tasks)[0]
    pd.testing.assert_frame_equal(first, second)
    path = intervals.improvement_figure(scores.matrices, "metaworld", tmp_path / "figure.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_one_seed_gets_no_interval_and_no_improvement_figure(tmp_path):
    single = _runs({"h3dp": {"a": [40]}, "dp": {"a": [35]}})
    scores = intervals.score_matrices(single, method_of)
    matrices = scores.matrices
    cells, _ = intervals.aggregate_table(matrices, scores.tasks)
    assert cells.loc[method_key("dp", "cpu"), "mean"] == "35.0 (n=1)"
    assert intervals.improvement_figure(matrices, "metaworld", tmp_path / "figure.png") is None


def test_only_tasks_every_method_has_enter_the_aggregate():
    runs = _runs({"h3dp": {"a": [50, 60, 70], "b": [10, 20]}, "dp": {"a": [30, 40], "c": [90]}})
    scores = intervals.score_matrices(runs, method_of)
    assert scores.tasks == ["a"] and not scores.left_out
    assert scores.matrices[method_key("h3dp", "cpu")].tolist() == [[0.5], [0.6], [0.7]]
    assert scores.matrices[method_key("dp", "cpu")].tolist() == [[0.3], [0.4]]


def test_runs_pair_up_by_count_not_by_seed_number_and_every_run_left_out_is_named():
    """The stratified bootstrap resamples each task on its own: a method needs as many runs on each
    task, not the same seed numbers. Runs beyond its fewest are left out, by name."""
    runs = _runs({"dp": {"a": [30, 40, 50], "b": [60]}})
    runs.loc[runs.task == "b", "seed"] = 7  # seed 7 on b, seeds 0-2 on a
    scores = intervals.score_matrices(runs, method_of)
    assert scores.matrices[method_key("dp", "cpu")].tolist() == [[0.3, 0.6]]
    assert scores.left_out == ["DP [ours, cpu]: seed 1 on a (as many runs as on its fewest task, b: 1)",
                               "DP [ours, cpu]: seed 2 on a (as many runs as on its fewest task, b: 1)"]
    # the same, as data (the vision comparison words it its own way from this)
    assert scores.unscored == {method_key("dp", "cpu"): [intervals.Unscored("a", (1, 2), "b", 1)]}
    lacking = intervals.score_matrices(runs, method_of, tasks=["a", "z"])
    assert not lacking.matrices and lacking.left_out == ["DP [ours, cpu]: no run on z"]


def test_three_seeds_on_one_task_show_their_range_not_a_95_percent_interval():
    """A percentile bootstrap of 3 runs on one task is their min and max (a draw of the lowest run
    three times has a chance of 1/27 > 2.5%): the cell says "range". 4 runs, or 3 on 2 tasks, get [ ]."""
    three = _runs({"h3dp": {"a": [46, 35, 39]}})
    cells, _ = intervals.aggregate_table(*_matrices_and_tasks(three))
    assert cells.loc[method_key("h3dp", "cpu"), "mean"] == "40.0 (range 35.0-46.0)"
    assert cells.loc[method_key("h3dp", "cpu"), "IQM"] == "40.0"
    for enough in (_runs({"h3dp": {"a": [46, 35, 39, 44]}}), _runs({"h3dp": {"a": [46, 35, 39], "b": [1, 2, 3]}})):
        cell = intervals.aggregate_table(*_matrices_and_tasks(enough))[0].loc[method_key("h3dp", "cpu"), "mean"]
        assert "[" in cell and "range" not in cell
    untied = [np.arange(n * m, dtype=float).reshape(n, m) for n, m in ((3, 1), (2, 2), (4, 1), (2, 3), (3, 2))]
    assert [intervals.too_few_for_an_interval(x) for x in untied] == [True, True, False, False, False]


def test_a_bound_at_a_tied_extreme_is_marked_and_checks_against_rliable():
    """Ties at a task's lowest make a draw of only the lowest runs likelier: 4 runs [0, 0, 50, 100]
    put the lower bound at 0 (a draw of four zeros has a chance of (2/4)^4 = 6%)."""
    tied = _runs({"dp": {"a": [0, 0, 50, 100]}})
    matrices, tasks = _matrices_and_tasks(tied)
    scores = matrices[method_key("dp", "cpu")]
    assert intervals.bounds_at_the_extremes(scores) == (True, False)
    _, interval = intervals._estimate(scores, intervals._rliable()[1].aggregate_mean)
    assert interval.ravel()[0] == 0.0 < interval.ravel()[1] < 1.0  # rliable's own bound is the floor
    cells, _ = intervals.aggregate_table(matrices, tasks)
    assert cells.loc[method_key("dp", "cpu"), "mean"].endswith("]†") and cells.loc[method_key("dp", "cpu"), "IQM"] \
        == "25.0"
    solved = _matrices_and_tasks(_runs({"dp3": {"a": [100, 100, 100, 100, 100]}}))
    assert intervals.aggregate_table(*solved)[0].iloc[0]["mean"] == "100.0 (range 100.0-100.0)"


def _matrices_and_tasks(runs: pd.DataFrame):
    scores = intervals.score_matrices(runs, method_of)
    return scores.matrices, scores.tasks


@pytest.mark.sim
@pytest.mark.slow  # the whole report, with bootstrap intervals, over every committed record
def test_report_ci_on_the_committed_records_writes_intervals_and_marks_older_code(tmp_path, capsys):
    """The committed run records regenerate a report from a clean clone; --ci adds the intervals
    table; a record whose policy source files changed since its commit is marked, not averaged in."""
    from harness.budgets import base_policy
    from harness.provenance import code_status, source_files
    from harness.registry import module_of
    from harness.runs import finished_records

    runs = tmp_path / "runs"
    shutil.copytree(ROOT / "results" / "runs", runs)
    assert main(["report", "--runs", str(runs), "--out", str(tmp_path / "report"), "--ci"]) == 0
    report = tmp_path / "report"
    # DP and DP3 ran both tasks with today's policy code: their intervals table exists; a row of
    # older code is left out of it rather than narrowing the shared tasks.
    only = tmp_path / "dp_dp3"
    for policy in ("dp", "dp3"):
        for task_dir in (ROOT / "results" / "runs" / "metaworld").iterdir():
            if (task_dir / policy).exists():
                for seed_dir in sorted((task_dir / policy / "cpu").glob("seed_*")):
                    destination = only / "metaworld" / task_dir.name / policy / "cpu" / seed_dir.name
                    copy_run_as_current_code(seed_dir, destination)
    assert main(["report", "--runs", str(only), "--out", str(tmp_path / "r2"), "--ci", "--table", "per_task"]) == 0
    intervals_md = (tmp_path / "r2" / "intervals_metaworld.md").read_text()
    for label, policy in (("DP", "dp"), ("DP3", "dp3")):
        # The column counts the seeds every task shares, however many the study has committed.
        seeds = min(len(list((only / "metaworld" / task).glob(f"{policy}/cpu/seed_*")))
                    for task in ("button-press-topdown", "drawer-open"))
        assert seeds >= 1 and f"| {label} [ours, cpu] |" in intervals_md
        assert re.search(rf"\| {label} \[ours, cpu\] \|[^\n]*\| {seeds} x 2 \|", intervals_md)
    text = (report / "per_task_metaworld.md").read_text()
    older = set()
    for record, _ in finished_records(runs):
        files = source_files(module_of("policies", base_policy(record.identity.policy)))
        assert files and all(f.startswith("policies/") for f in files)
        if code_status(record.code_sha, files) == "older" and record.identity.suite == "metaworld":
            older.add(record.code_sha[:7])
    # Each group of older runs (one policy code and budget) is one row, named by the commit of its
    # earliest run; every older metaworld run's group is among the rows.
    from harness.report.load import load_runs

    frame = load_runs(runs)
    for _, group in frame[frame.code_status == "older"].groupby(["policy", "budget", "code_version"]):
        if (group.suite == "metaworld").any():  # named by its earliest run, in whichever suite
            assert f"(older code {group.sort_values('started').code_sha.iloc[0]}" in text
            assert older <= set(frame[frame.code_status == "older"].code_sha)


def test_older_code_rows_enter_the_intervals_only_when_asked(tmp_path, capsys):
    import json

    source = ROOT / "results" / "runs" / "metaworld" / "button-press-topdown"
    runs = tmp_path / "runs" / "metaworld" / "button-press-topdown"
    for policy in ("dp", "dp3"):
        for seed in (0, 1):
            copy_run_as_current_code(source / policy / "cpu" / f"seed_{seed}", runs / policy / "cpu" / f"seed_{seed}")
    for seed in (0, 1):  # DP3's code, as if it had changed since
        path = runs / "dp3" / "cpu" / f"seed_{seed}" / "run.json"
        path.write_text(json.dumps({**json.loads(path.read_text()), "policy_source_hash": "0" * 64}))
    assert main(["report", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "a"), "--ci",
                 "--table", "per_task"]) == 0
    assert "DP3" not in (tmp_path / "a" / "intervals_metaworld.md").read_text()
    assert not (tmp_path / "a" / "probability_of_improvement_metaworld.png").exists()  # DP alone
    assert main(["report", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "b"), "--ci", "--older-code",
                 "--table", "per_task"]) == 0
    assert "| DP3 (older code " in (tmp_path / "b" / "intervals_metaworld.md").read_text()
    assert (tmp_path / "b" / "probability_of_improvement_metaworld.png").exists()
    capsys.readouterr()
    assert main(["report", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "c"), "--older-code"]) == 2
    assert capsys.readouterr().err.strip() == "error: --older-code widens --ci's intervals and figure: give --ci too"
    assert not (tmp_path / "c").exists()


def test_runs_of_one_policy_code_share_a_row_whatever_commit_they_ran_at(tmp_path):
    """Seeds run at different commits with the same policy files aggregate into one row; another
    policy code is a row of its own."""
    import json

    from harness.report.aggregate import aggregate
    from harness.report.load import load_runs

    source = ROOT / "results" / "runs" / "metaworld" / "button-press-topdown" / "dp" / "cpu"
    runs_at = [("2222222bbbb", "a" * 64, "2026-12-01T10:00:00+00:00"),  # the first commit, by start time
               ("1111111aaaa", "a" * 64, "2026-12-02T10:00:00+00:00"),
               ("3333333cccc", "b" * 64, "2026-12-03T10:00:00+00:00")]
    for seed, (sha, source_hash, started) in enumerate(runs_at):
        target = tmp_path / "metaworld" / "button-press-topdown" / "dp" / "cpu" / f"seed_{seed}"
        shutil.copytree(source / f"seed_{seed}", target)
        record = json.loads((target / "run.json").read_text())
        record.update(code_sha=sha, policy_source_hash=source_hash, started=started)
        (target / "run.json").write_text(json.dumps(record))
    runs = load_runs(tmp_path)
    assert sorted(runs.note) == ["older code 2222222 +1", "older code 2222222 +1", "older code 3333333"]
    rows = aggregate(runs).set_index("note")
    assert rows.n_seeds.to_dict() == {"older code 2222222 +1": 2, "older code 3333333": 1}


def test_a_seed_copied_twice_under_one_runs_root_counts_once(tmp_path, capsys):
    """Two records of one seed (a copy in another folder) make one sample of the row's mean: the later run."""
    import json

    from harness.report.aggregate import aggregate
    from harness.report.load import load_runs

    source = ROOT / "results" / "runs" / "metaworld" / "button-press-topdown" / "dp" / "cpu"
    for seed in (0, 1):
        copy_run_as_current_code(source / f"seed_{seed}", tmp_path / "a" / "metaworld" / "bpt" / f"seed_{seed}")
    copy = tmp_path / "b" / "seed_1_again"
    copy_run_as_current_code(source / "seed_1", copy)
    record = json.loads((copy / "run.json").read_text())
    record.update(started="2999-01-01T00:00:00+00:00", success_top_k=0.0)  # the later run of seed 1
    (copy / "run.json").write_text(json.dumps(record))
    runs = load_runs(tmp_path)
    assert sorted(runs.seed) == [0, 1] and str(copy) in set(runs.path)
    left_out = tmp_path / "a" / "metaworld" / "bpt" / "seed_1"
    assert capsys.readouterr().out.strip() == (
        f"warning: {left_out} repeats seed 1 of dp on metaworld/button-press-topdown (cpu); "
        f"the report uses the later run, {copy}")
    seed_0 = 100 * json.loads((source / "seed_0" / "run.json").read_text())["success_top_k"]
    assert aggregate(runs).success_mean.tolist() == [seed_0 / 2]


def test_code_status_reads_git():
    from harness.provenance import code_sha, code_status, source_files

    files = source_files("policies.dp.modeling_dp")
    assert "policies/common/unet1d.py" in files and "policies/common/multiscale_vq.py" not in files
    head = code_sha()
    assert code_status(head, files) == ("uncommitted" if head.endswith("-dirty") else "current")
    assert code_status("0" * 40, files) == "unknown"  # not a commit of this history
    assert code_status("abc-dirty", files) == "uncommitted"


def test_a_record_of_todays_policy_files_is_current_even_from_a_dirty_tree():
    """A run records the hash of its policy's source files; the report compares it with today's."""
    from harness.policy_factory import policy_source_hash
    from harness.report.load import code_note
    from harness.runs import finished_records

    record, _ = next((r, p) for r, p in finished_records(ROOT / "results" / "runs") if r.identity.policy == "dp")
    record.policy_source_hash, record.code_sha = policy_source_hash("dp"), "0123456789abcdef-dirty"
    assert code_note(record) == ""
    record.policy_source_hash = "0" * 64
    assert code_note(record) == "uncommitted code 0123456, policy files 00000000"
    record.code_sha = "0123456789abcdef"
    assert code_note(record) == "older code 0123456"


def test_the_current_codes_tasks_pick_the_intervals_and_every_row_or_run_left_out_is_said(tmp_path, capsys):
    """An older-code row (let in by --older-code) without a run on a task the current code shares
    is left out and named, instead of narrowing every row's tasks; so is a run beyond a method's
    fewest per task, and a record that did not finish."""
    import json

    source = ROOT / "results" / "runs" / "metaworld"
    runs = tmp_path / "runs" / "metaworld"
    for task, policy, seed in [("button-press-topdown", "dp", 0), ("button-press-topdown", "dp", 1),
                               ("drawer-open", "dp", 0), ("button-press-topdown", "dp3", 0),
                               ("button-press-topdown", "dp3", 1), ("button-press-topdown", "dp_depth", 0)]:
        copy_run_as_current_code(source / task / policy / "cpu" / f"seed_{seed}",
                                 runs / task / policy / "cpu" / f"seed_{seed}")
    for seed in (0, 1):  # DP3's code, as if it had changed since
        path = runs / "button-press-topdown" / "dp3" / "cpu" / f"seed_{seed}" / "run.json"
        path.write_text(json.dumps({**json.loads(path.read_text()), "policy_source_hash": "0" * 64}))
    unfinished = runs / "button-press-topdown" / "dp_depth" / "cpu" / "seed_0"
    (unfinished / "run.json").write_text(json.dumps({**json.loads((unfinished / "run.json").read_text()),
                                                     "status": "running"}))
    capsys.readouterr()
    assert main(["report", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "a"), "--ci", "--older-code",
                 "--table", "per_task"]) == 0
    out = capsys.readouterr().out
    assert f"note: {unfinished} is left out: status 'running'" in out
    assert "metaworld intervals: left out DP [ours, cpu]: seed 1 on button-press-topdown (as many runs as on its " \
           "fewest task, drawer-open: 1)" in out
    assert "metaworld intervals: left out DP3 (older code " in out and "[ours, cpu]: no run on drawer-open" in out
    table = (tmp_path / "a" / "intervals_metaworld.md").read_text()
    assert "| DP [ours, cpu] |" in table and "1 x 2" in table and "DP3" not in table
    per_task = (tmp_path / "a" / "per_task_metaworld.md").read_text()
    dp_row = next(line for line in per_task.splitlines() if line.startswith("| DP [ours, cpu]"))
    assert dp_row.count("(n=1)") == 1  # drawer-open's one seed beside button-press-topdown's two
    assert main(["report", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "b"), "--ci",
                 "--table", "per_task"]) == 0
    assert "metaworld intervals: left out DP3 (older code " in capsys.readouterr().out
    shutil.rmtree(runs / "drawer-open")  # DP alone now lacks no task; add one only DP3 (current here) ran
    copy_run_as_current_code(source / "drawer-open" / "dp3" / "cpu" / "seed_0",
                             runs / "drawer-open" / "dp3" / "cpu" / "seed_0")
    assert main(["report", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "c"), "--ci",
                 "--table", "per_task"]) == 0
    assert "metaworld intervals: left out task drawer-open: no run of DP [ours, cpu]" in capsys.readouterr().out


def test_a_seed_recorded_with_and_without_its_policy_hash_counts_once(tmp_path, capsys):
    """A record older than the policy-hash field is compared through git; when that says it is today's
    code, it carries today's hash, so a rerun of its seed that records the hash repeats it."""
    import json

    from harness.policy_factory import policy_source_hash
    from harness.provenance import code_sha
    from harness.report.aggregate import aggregate
    from harness.report.load import load_runs
    from harness.runs import read_record

    source = ROOT / "results" / "runs" / "metaworld" / "button-press-topdown" / "dp" / "cpu" / "seed_0"
    if read_record(source / "run.json").policy_source_hash is not None:
        pytest.skip("the committed DP seed 0 records its policy hash")
    head = code_sha()
    if head.endswith("-dirty"):
        pytest.skip("git can say a record is today's code only on a clean tree")
    original = tmp_path / "a" / "seed_0"
    shutil.copytree(source, original)
    # As if it had run at HEAD: git then says it is today's policy code (whatever came after the study).
    (original / "run.json").write_text(json.dumps({**json.loads((original / "run.json").read_text()),
                                                   "code_sha": head}))
    rerun = tmp_path / "b" / "seed_0"
    shutil.copytree(original, rerun)
    record = json.loads((rerun / "run.json").read_text())
    record.update(policy_source_hash=policy_source_hash("dp"), started="2999-01-01T00:00:00+00:00")
    (rerun / "run.json").write_text(json.dumps(record))
    runs = load_runs(tmp_path)
    assert "repeats seed 0 of dp" in capsys.readouterr().out
    assert aggregate(runs).n_seeds.tolist() == [1]


def test_two_dirty_trees_at_one_commit_are_two_rows(tmp_path):
    """Runs of uncommitted code name their policy files' hash: two different dirty trees at one
    commit make two rows, so neither's seed 0 is counted twice in one mean."""
    import json

    from harness.report.aggregate import aggregate
    from harness.report.load import load_runs

    source = ROOT / "results" / "runs" / "metaworld" / "button-press-topdown" / "dp" / "cpu" / "seed_0"
    for name, source_hash in (("x", "a" * 64), ("y", "b" * 64)):
        target = tmp_path / name / "seed_0"
        shutil.copytree(source, target)
        record = json.loads((target / "run.json").read_text())
        record.update(code_sha="1234567abcdef-dirty", policy_source_hash=source_hash)
        (target / "run.json").write_text(json.dumps(record))
    rows = aggregate(load_runs(tmp_path))
    assert sorted(rows.note) == ["uncommitted code 1234567, policy files aaaaaaaa",
                                 "uncommitted code 1234567, policy files bbbbbbbb"]
    assert rows.n_seeds.tolist() == [1, 1]


def test_ablation_variants_get_their_own_intervals_beside_the_method_they_vary(tmp_path, capsys):
    """--ci: our methods' table leaves variants out; a second table and figure put each variant beside
    the method it varies, so "which component counts" gets the same statistics."""
    import json

    from harness.policy_factory import policy_source_hash

    source = ROOT / "results" / "runs" / "metaworld" / "button-press-topdown"
    runs = tmp_path / "runs" / "metaworld" / "button-press-topdown"
    for policy, seed, as_policy in [("h3dp", 0, "h3dp"), ("h3dp", 1, "h3dp"), ("h3dp", 2, "h3dp-no-layering"),
                                    ("dp", 0, "dp"), ("dp", 1, "dp")]:
        target = runs / as_policy / "cpu" / f"seed_{seed % 2}"
        shutil.copytree(source / policy / "cpu" / f"seed_{seed}", target)
        record = json.loads((target / "run.json").read_text())
        # H3DP's code as if changed since; DP's as today's (whatever came after the committed study)
        older = {"policy_source_hash": "0" * 64 if policy == "h3dp" else policy_source_hash("dp")}
        (target / "run.json").write_text(json.dumps({**record, "policy": as_policy, "seed": seed % 2, **older}))
    shutil.copytree(source / "h3dp" / "cpu" / "seed_1", runs / "h3dp-no-layering" / "cpu" / "seed_1")
    record = json.loads((runs / "h3dp-no-layering" / "cpu" / "seed_1" / "run.json").read_text())
    (runs / "h3dp-no-layering" / "cpu" / "seed_1" / "run.json").write_text(
        json.dumps({**record, "policy": "h3dp-no-layering", "policy_source_hash": "0" * 64}))
    # H3DP's run on another task, of the current code, does not narrow the variants' table to nothing.
    elsewhere = tmp_path / "runs" / "metaworld" / "drawer-open" / "h3dp" / "cpu" / "seed_0"
    shutil.copytree(ROOT / "results" / "runs" / "metaworld" / "drawer-open" / "h3dp" / "cpu" / "seed_0", elsewhere)
    record = json.loads((elsewhere / "run.json").read_text())
    (elsewhere / "run.json").write_text(json.dumps({**record, "policy_source_hash": policy_source_hash("h3dp")}))
    assert main(["report", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "out"), "--ci", "--older-code",
                 "--table", "per_task"]) == 0
    # The methods share no task here (DP on one, today's H3DP on the other): no methods' table.
    assert "metaworld: no task that all these rows ran" in capsys.readouterr().out
    assert not (tmp_path / "out" / "intervals_metaworld.md").exists()
    variants = (tmp_path / "out" / "intervals_variants_metaworld.md").read_text()
    assert "H3DP (older code" in variants and "DP [ours, cpu]" not in variants
    assert any("layering" in line for line in variants.splitlines()[2:])
    assert (tmp_path / "out" / "probability_of_improvement_variants_metaworld.png").exists()
    shutil.rmtree(tmp_path / "runs" / "metaworld" / "drawer-open")
    assert main(["report", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "again"), "--ci",
                 "--older-code", "--table", "per_task"]) == 0
    methods = (tmp_path / "again" / "intervals_metaworld.md").read_text()
    assert "| DP [ours, cpu] |" in methods and "H3DP (older code" in methods and "layering" not in methods


def test_a_run_under_a_lever_is_a_method_of_its_own(tmp_path):
    """A run trained with a policy option its budget does not set (`--option dp.proprio_mask=true`) is
    named by it, in a row of its own, never averaged with the runs of the budget's options."""
    import json

    from harness.report.load import load_runs, options_note
    from harness.runs import read_record

    source = ROOT / "results" / "runs" / "metaworld" / "button-press-topdown" / "dp" / "cpu"
    runs = tmp_path / "runs" / "metaworld" / "button-press-topdown" / "dp" / "cpu"
    for seed in (0, 1):
        copy_run_as_current_code(source / f"seed_{seed}", runs / f"seed_{seed}")
    path = runs / "seed_1" / "run.json"
    record = json.loads(path.read_text())
    record["config"]["policy_options"] = {**record["config"]["policy_options"], "proprio_mask": True}
    path.write_text(json.dumps(record))
    assert options_note(read_record(runs / "seed_0" / "run.json")) == ""
    assert options_note(read_record(path)) == "proprio_mask=true"
    frame = load_runs(tmp_path / "runs")
    assert sorted(frame.note) == ["", "proprio_mask=true"]
    assert main(["report", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "report"), "--table",
                 "per_task"]) == 0
    table = (tmp_path / "report" / "per_task_metaworld.md").read_text()
    assert "| DP [ours, cpu] |" in table and "| DP (proprio_mask=true) [ours, cpu] |" in table
