"""`harness report`: finished runs -> every table of the paper, shaped like the paper's, with its
numbers beside ours (`--table NAME`, default all; `--compare-paper` adds a `Δ paper` column).

Writes into --out:
  results_long.csv             one row per (suite, group, task, policy, budget, source) with
                               success_mean, success_std, n_seeds (source = ours | paper)
  <table>.{tex,md}             each table: booktabs LaTeX (best cell bold, "—" where no run) and Markdown
                               (per_task_<suite> for the per-task table)
  tables.tex, tables.md        a standalone LaTeX document inputting every table written; all Markdown
  learning_curves_<suite>.png  success vs epoch, mean ± std over seeds, per task and policy
  cost_<suite>.md              (with per_task) each row's runs and their wall and CPU hours
  runs_<suite>.md              (with per_task) every finished run, a line each: success, reliance, fit,
                               cost, commit and folder
  vision_<suite>, reliance_by_epoch_<suite>, vision_inputs_<suite>, offline_fit_<suite>  (with per_task,
                               where runs have them) does each policy read its images, and fit its demos:
                               a row per (task, method) (VISION_TABLES below)
  intervals_<suite>.{tex,md}, probability_of_improvement_<suite>.png   (--ci) rliable's intervals
  vision_comparison_<suite>.md (--ci) each pair of rows compared where both use vision, with a verdict
Success is in percent; per seed it is the top-k metric of Section 4.1.1 (see harness.evaluate.metrics).
Inputs besides the runs: `expert_success_<suite>.csv` (from `harness expert-success`) in the runs
root or results/, and `<runs>/bench/inference_speed.csv` (from `harness bench inference`).

This module says which tables are written, with what captions; the jobs are beside it: load.py
(finished runs, their policy code's provenance, their cost), aggregate.py (over seeds, the paper's
rows, the summary, per-task and cost tables), tables.py (row identities and the comparison tables),
latex.py (LaTeX and Markdown), figures.py, vision.py (vision reliance), intervals.py (--ci),
vision_comparison.py (--ci: the study's reading rule, applied).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from harness.atomic import write_text_atomic
from harness.budgets import base_policy
from harness.errors import HarnessError
from harness.report import intervals, tables, vision, vision_comparison
from harness.report.aggregate import (
    COST_NOTE,
    aggregate,
    cost_table,
    paper_rows,
    per_task_table,
    summary_table,
    top_k_caption,
    values_phrase,
)
from harness.report.comparisons import COMPARISONS, TABLE_NAMES
from harness.report.figures import learning_curves, method_styles, suite_methods
from harness.report.latex import TableWriter, console_view, labelled, not_run_here
from harness.report.load import current_code_rows, expert_csvs, load_runs
from harness.report.markdown import to_markdown
from harness.report.tables import RowKey, method_key, method_of, row_label

# The captions' protocol: what a per-seed number is, how seeds combine (the tables with a std), and
# what the row notes mean.
PER_SEED = ("Success rates in \\%; per training seed {k} of its evaluation success rates over training, the "
            "untrained (epoch-0) evaluation excluded (Section 4.1.1's top-k protocol), {episodes} evaluation "
            "episodes of at most {cap} steps each")

ACROSS_SEEDS = ("mean $\\pm$ population std (ddof 0) over {seeds} seed(s), (n=N) where a cell has fewer seeds "
                "than others")

NOTES = ("rows marked (paper) are the paper's numbers; a row marked (older code SHA) ran on a commit whose policy "
         "source files differ from the current ones (SHA +n: its runs, in any suite, ran at SHA and n later commits "
         "with the same policy files), (uncommitted code SHA, policy files H) on a dirty tree whose policy files "
         "hash to H; --- = no run.")


# Not paper tables: whether each policy uses its visual input and fits its demos. Per suite where a run
# has the column: name, which runs have it, the table, its caption.
VISION_TABLES = (
    ("vision", lambda runs: runs.vision.map(bool), vision.vision_table,
     "Vision reliance (not a paper table): the final weights' relative rise of the held-out loss when the visual "
     "input is shuffled across windows (harness.evaluate.vision; about 0: the policy acts from proprioception alone), "
     "mean $\\pm$ std over seeds, beside the runs' mean success; for a policy whose condition changes along the "
     "reverse process (H3DP's coarse-to-fine stages), the reliance of each stage's timesteps, mean over seeds. "),
    ("reliance_by_epoch", lambda runs: runs.vision.map(bool), vision.reliance_by_epoch_table,
     "Vision reliance during training (not a paper table): at each evaluation epoch, the reliance of the weights "
     "evaluated then (the same probe as above, on the same held-out windows), mean $\\pm$ std over the seeds probed "
     "then, (n=N) where fewer than the row's seeds were; steps per epoch turns an epoch into training steps; the "
     "learning curves' reliance panels draw it. "),
    ("vision_inputs", lambda runs: runs.inputs.notna(), vision.input_table,
     "Reliance by input (not a paper table): the final weights' relative rise of the held-out loss with one input "
     "alone shuffled across windows, the others kept (`harness analyze reliance`; its visual inputs together give "
     "the vision reliance above), mean $\\pm$ std over the seeds analysed. "),
    ("offline_fit", lambda runs: runs.fit.notna(), vision.fit_table,
     "Offline fit (not a paper table): the final weights' executed actions' mean absolute error against the "
     "demonstrator's (environment units, lower is better; `harness analyze fit`, its --seed and --device in each "
     "run's offline\\_fit.json) on windows of the training demos and a constant training-mean action's there, then "
     "on held-out demos (unseen layouts), on those with every visual input from another window, and the mean "
     "action's on them, mean $\\pm$ std over the seeds analysed. "),
)


def write_report(runs_root: Path, out: Path, table_names: list[str] | None = None,
                 compare_paper: bool = False, ci: bool = False, older_code: bool = False) -> pd.DataFrame:
    """Every table asked for; `ci` adds, per suite, an `intervals_<suite>` table (rliable's mean and
    IQM of our methods with bootstrap intervals) and the probability-of-improvement figure
    (harness.report.intervals); `older_code` lets rows of older code into those too, under their
    own labels, where they have runs on the tasks the current code's methods share."""
    names = list(table_names or TABLE_NAMES)
    unknown = sorted(set(names) - set(TABLE_NAMES))
    if unknown:
        raise HarnessError(f"unknown table(s) {', '.join(unknown)}; known: {', '.join(TABLE_NAMES)}")
    runs = load_runs(runs_root)
    needs_runs = [n for n in names if n not in ("expert", "inference_speed")]
    if runs.empty and needs_runs:
        raise HarnessError(f"no completed runs under {runs_root}; train some with `harness run`")
    out.mkdir(parents=True, exist_ok=True)
    writer = TableWriter(out, compare_paper)
    suites = list(dict.fromkeys(runs.suite)) if not runs.empty else []
    ours = aggregate(runs) if not runs.empty else pd.DataFrame()
    long = pd.concat([ours, paper_rows(runs)], ignore_index=True)
    seeds = ", ".join(str(n) for n in sorted(set(ours.n_seeds))) if not ours.empty else "0"
    per_seed = PER_SEED.format(k=top_k_caption(runs), episodes=values_phrase(runs, "episodes"),
                               cap=values_phrase(runs, "episode_cap"))
    protocol = f"{per_seed}, {ACROSS_SEEDS.format(seeds=seeds)}; {NOTES}" + not_run_here(suites)
    written = []
    if needs_runs:
        csv = long.assign(method=long.method.map(row_label)).to_csv(index=False, float_format="%.2f")
        write_text_atomic(out / "results_long.csv", csv)
        written.append(out / "results_long.csv")
    if "summary" in names:
        cells, means = summary_table(long)
        writer.table("summary", cells, means, "Success per task group: our columns are means over the group's "
                     "tasks that have runs; Average $\\pm$ std is Table 1's aggregation, the mean of the group "
                     "means $\\pm$ their sample std (ddof 1) across groups, over the tasks all our methods were "
                     "run on (--- for a row without all of them; no std with one group); the capitalised columns "
                     "are the paper's Table 1 as printed (all its tasks). "
                     f"{per_seed}, per task the mean over {seeds} seed(s); {NOTES}" + not_run_here(suites))
        print(to_markdown(labelled(console_view(cells, means))))
    if "per_task" in names:
        for suite in suites:
            cells, means = per_task_table(long, suite)
            writer.table(f"per_task_{suite}", cells, means, f"Success per task on {suite} (the appendix's "
                         "per-task table). " + protocol)
            written.append(learning_curves(runs, suite, out))
            of_suite = runs[runs.suite == suite]
            for name, present, table_of, caption in VISION_TABLES:
                if present(of_suite).any():
                    cells, means = table_of(runs, suite, method_key)
                    writer.table(f"{name}_{suite}", cells, means, caption + per_seed, paper_delta=False)
            layout_figure = vision.success_by_layout(runs, suite, out, method_key,
                                                     method_styles(suite_methods(runs[runs.suite == suite])))
            if layout_figure is not None:
                written.append(layout_figure)
            # Not a paper table: what the runs behind it cost (Markdown only).
            write_text_atomic(out / f"cost_{suite}.md", to_markdown(labelled(cost_table(runs, suite))) + COST_NOTE)
            written.append(out / f"cost_{suite}.md")
            # Not a paper table: every run behind the rows, a line each (Markdown only).
            write_text_atomic(out / f"runs_{suite}.md",
                              to_markdown(vision.run_table(runs, suite, method_key, runs_root)) + vision.RUNS_NOTE)
            written.append(out / f"runs_{suite}.md")
    if ci:
        for suite in suites:
            written += _write_intervals(writer, runs, suite, out, f"{per_seed}; {NOTES}", older_code)
            written += _write_vision_comparison(runs[runs.suite == suite], suite, out)
    if "expert" in names:
        csvs = expert_csvs(runs_root)
        if csvs:
            cells, means = tables.expert_table(csvs)
            writer.table("expert", cells, means, "Expert success rates (\\%) measured here beside the paper's "
                         "(200 episodes each); `harness expert-success`.", paper_delta=False)
        else:
            print("expert: no expert_success_<suite>.csv (run `harness expert-success`); table skipped")
    for name in [n for n in names if n in COMPARISONS]:
        spec = COMPARISONS[name]
        cells, means = tables.comparison_table(spec, ours if not ours.empty else _empty_ours())
        writer.table(name, cells, means, f"{spec.caption}. Columns: the paper's tasks, then tasks we ran; "
                     "Average: for our rows over the tasks all our filled rows share, for the paper's as printed "
                     "(or over its tasks). " + protocol)
    if "inference_speed" in names:
        bench = Path(runs_root) / "bench" / "inference_speed.csv"
        if bench.exists():
            cells, means = tables.inference_table(pd.read_csv(bench))
            writer.table("inference_speed", cells, means, "Closed-loop control rate (environment steps per "
                         "second, rendering included) on this machine, synchronous vs asynchronous inference "
                         "(Appendix D.1), beside the paper's FPS; `harness bench inference`.", paper_delta=False)
        else:
            print(f"inference_speed: no {bench} (run `harness bench inference --out {bench.parent}`); table skipped")
    writer.finish()
    written += [out / f"{name}.tex" for name, _, _ in writer.written] + [out / "tables.tex", out / "tables.md"]
    print("wrote " + ", ".join(str(p) for p in written))
    return long


def _write_intervals(writer: TableWriter, runs: pd.DataFrame, suite: str, out: Path, protocol: str,
                     older_code: bool) -> list[Path]:
    """`--ci`: the suite's intervals table and probability-of-improvement figure for our methods and
    controls (not ablation variants), and, where the suite has ablation variants, one more for the
    variants beside the methods they vary (`intervals_variants_<suite>`)."""
    from harness.budgets import ablation_variants

    in_suite = runs[runs.suite == suite]
    is_variant = in_suite.policy.isin(ablation_variants())
    written = []
    if is_variant.all():
        print(f"{suite}: only ablation variants, no methods; intervals table skipped")
    else:
        written += _write_interval_table(writer, in_suite[~is_variant], suite, "", out, protocol, older_code)
    if is_variant.any():
        # The variants' own tasks: the method they vary may have run more, which is not the question here.
        ablated = in_suite[is_variant]
        bases = in_suite[in_suite.policy.isin({base_policy(p) for p in ablated.policy}) & in_suite.task.isin(
            set(ablated.task))]
        written += _write_interval_table(writer, pd.concat([bases, ablated]), suite, "variants", out, protocol,
                                         older_code)
    return written


def _write_interval_table(writer: TableWriter, methods: pd.DataFrame, suite: str, kind: str, out: Path, protocol: str,
                          older_code: bool) -> list[Path]:
    """One intervals table and its figure over `methods`' runs (`kind`: "" for our methods, "variants"
    for ablation variants beside the methods they vary), over the tasks the current code's rows share;
    with `older_code`, rows of older code enter when they have runs on all of them. Every row, run and
    task left out is named."""
    name = f"{kind}_{suite}" if kind else suite
    what = "Ablation variants and the methods they vary" if kind else "Our methods"
    current = current_code_rows(methods)
    if not older_code:
        for row in _older_code_rows(methods, current):
            print(f"{name} intervals: left out {row.label()}: not the current code (--older-code lets it in)")
        methods = current
    scores = intervals.score_matrices(current, method_of)
    if older_code:
        scores = intervals.score_matrices(methods, method_of, scores.tasks)
    ran = {task: {method_of(key).label() for key in zip(g.policy, g.budget, g.note, strict=True)}
           for task, g in current.groupby("task")}
    everyone = set().union(*ran.values())
    for task in sorted(set(methods.task) - set(scores.tasks)):
        lacking = ", ".join(sorted(everyone - ran.get(task, set())))
        print(f"{name} intervals: left out task {task}: no run of {lacking}")
    for line in scores.left_out:
        print(f"{name} intervals: left out {line}")
    if not scores.matrices:
        print(f"{name}: no task that all these rows ran" + ("" if older_code else " (of the current code)")
              + "; intervals table skipped")
        return []
    matrices, tasks = scores.matrices, scores.tasks
    cells, means = intervals.aggregate_table(matrices, tasks)
    few = any(intervals.too_few_for_an_interval(m) for m in matrices.values())
    runs_counts = ", ".join(str(n) for n in sorted({m.shape[0] for m in matrices.values()}))
    writer.table(f"intervals_{name}", cells, means, f"{what} on {suite} over the {len(tasks)} task(s) all of "
                 f"them ran, {runs_counts} run(s) (seeds) per task: mean and interquartile mean (IQM; with fewer than "
                 "4 runs in all, their mean) of the per-seed, per-task success with percentile stratified-bootstrap "
                 "intervals (rliable; runs resampled within each task, the tasks held fixed: they cover run-to-run "
                 "variation on these tasks, not task variation; nominal 95\\%, which a bootstrap over few runs "
                 "covers less often; the top-k's upward bias is inside the per-seed metric and no interval corrects "
                 "it; n=1: one run, no interval)."
                 + (" Too few runs for a bound: where 2.5\\% or more of the bootstrap draws repeat every task's "
                    "lowest (highest) runs, the bound is that draw's mean, the lowest (highest) a draw can take. "
                    "range a-b: both bounds are, from the mean of each task's lowest run to the mean of each task's "
                    "highest; [a, b]\\dag: one is; no IQM interval then." if few else "")
                 + " " + protocol, paper_delta=False)
    figure = intervals.improvement_figure(matrices, f"{suite}{' (ablation variants)' if kind else ''}",
                                          out / f"probability_of_improvement_{name}.png")
    if figure is None:
        print(f"{name}: no pair of rows with 2 or more seeds each; probability-of-improvement figure skipped")
    return [figure] if figure else []


def _write_vision_comparison(in_suite: pd.DataFrame, suite: str, out: Path) -> list[Path]:
    """`--ci`: each pair of the current code's rows compared where both use vision (where any run of
    the suite measured reliance); the rows of older code left out are named below the table."""
    if not in_suite.vision.map(bool).any():
        return []
    current = current_code_rows(in_suite)
    older_rows = [row.label() for row in _older_code_rows(in_suite, current)]
    path = out / f"vision_comparison_{suite}.md"
    write_text_atomic(path, vision_comparison.comparison_markdown(
        vision_comparison.compare_pairs(current), suite, current_code=bool(current.current_code.any()),
        older_rows=older_rows))
    return [path]


def _older_code_rows(methods: pd.DataFrame, current: pd.DataFrame) -> list[RowKey]:
    """The rows of `methods` that `current` (its current code's rows) leaves out, in their order."""
    older = methods[~methods.index.isin(current.index)]
    return [method_of(key) for key in dict.fromkeys(zip(older.policy, older.budget, older.note, strict=True))]


def _empty_ours() -> pd.DataFrame:
    return pd.DataFrame(columns=["policy", "budget", "note", "task", "success_mean", "success_std"])
