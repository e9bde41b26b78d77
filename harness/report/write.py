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
  intervals_<suite>.{tex,md}, probability_of_improvement_<suite>.png   (--ci) rliable's intervals
Success is in percent; per seed it is the top-k metric of Section 4.1.1 (see harness.evaluate.metrics).
Inputs besides the runs: `expert_success_<suite>.csv` (from `harness expert-success`) in the runs
root or results/, and `<runs>/bench/inference_speed.csv` (from `harness bench inference`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import numpy as np
import pandas as pd

from harness import provenance, registry
from harness.atomic import write_atomic, write_text_atomic
from harness.budgets import base_policy
from harness.errors import HarnessError
from harness.evaluate.metrics import across_seeds, paper_average, top_k_for_suite, top_k_kind
from harness.provenance import REPO_ROOT
from harness.report import intervals, paper, tables, vision
from harness.report.markdown import to_markdown
from harness.report.tables import METHOD_NAMES, RowKey, format_cell, ordered, row_label, row_source, with_paper_delta
from harness.runs import run_records

TABLE_NAMES = ("summary", "per_task", "expert", *tables.COMPARISONS, "inference_speed")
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
COST_NOTE = ("\nFinished runs, one per seed (failed, interrupted and repeated runs are not counted). Per run: its "
             "training epochs and evaluations summed over every session that ran them (set-up and work lost to an "
             "interruption left out); for a record older than those fields, its one session, set-up included, if "
             "it ran in one. CPU: the run's process and its evaluation workers.\n")
# A run's record is stamped `started` just before its timer starts: a one-session run's start and
# finish lie no further apart than its session's seconds and this.
ONE_SESSION_SLACK_SECONDS = 60
POLICY_OF_METHOD = {name: policy for policy, name in METHOD_NAMES.items()}


def method_key(policy: str, budget: str, note: str = "") -> RowKey:
    """Our row of a policy or ablation variant at a budget."""
    from harness.budgets import variants

    name = METHOD_NAMES.get(policy) or variants().get(policy, {}).get("label", policy)
    return RowKey(name, "ours", budget, note)


def provenance_note(policy_provenance: dict) -> str:
    """What a reader must see beside the method name (e.g. an encoder left at random initialisation)."""
    return "random init" if policy_provenance.get("encoder_weights") == "random" else ""


# "uncommitted" names the policy files' hash too: two dirty trees at one commit are two codes.
CODE_NOTES = {"older": "older code {sha}", "uncommitted": "uncommitted code {sha}, policy files {files}",
              "unknown": "code {sha} unknown here"}


def _code_note(status: str, sha: str, files_hash: str | None) -> str:
    """CODE_NOTES' text of a code origin ("" for this checkout's code)."""
    files = files_hash[:8] if files_hash else "unrecorded"
    return CODE_NOTES[status].format(sha=sha, files=files) if status else ""


@dataclass(frozen=True)
class CodeOrigin:
    """Which policy code a run trained with, against this checkout's."""

    status: str  # "" (this checkout's policy code), or a key of CODE_NOTES
    files_hash: str | None  # its policy files' source hash (recorded, else read from git); None: not known;
    # "" for a policy from an outside package (not this repository's to compare)
    code_sha: str  # the commit it ran at, as recorded

    @property
    def sha(self) -> str:
        """The commit, 7 digits, as the notes print it."""
        return self.code_sha[:7]

    @property
    def version(self) -> str:
        """What names that code: its policy files' hash where known, else its commit."""
        return self.files_hash if self.files_hash is not None else f"commit {self.code_sha}"

    @property
    def note(self) -> str:
        """CODE_NOTES' text ("" for this checkout's code)."""
        return _code_note(self.status, self.sha, self.files_hash)


def code_origin(record) -> CodeOrigin:
    """Whether a run trained on this checkout's policy code: the same source files (its policy's
    modules and what they import from this repository) or not. A record holds the hash of those
    files; an older record without it is compared through git (its commit against HEAD). The
    harness's own files are not compared."""
    from harness.policy_factory import policy_source_files

    files = policy_source_files(record.identity.policy)
    if not files and registry.module_of("policies", base_policy(record.identity.policy)):
        return CodeOrigin("", "", record.code_sha)  # a policy from an outside package: not this repository's to compare
    files_hash = record.policy_source_hash
    if files_hash is not None and files:
        if files_hash == provenance.source_hash(files):
            return CodeOrigin("", files_hash, record.code_sha)
        status = "uncommitted" if record.code_sha.endswith("-dirty") else "older"
    else:
        status = provenance.code_status(record.code_sha, files)
        if status == "current":  # today's hash, as a record holding it would: one seed, one version
            return CodeOrigin("", provenance.source_hash(files), record.code_sha)
        files_hash = provenance.source_hash_at(record.code_sha, files) if status == "older" else None
    return CodeOrigin(status, files_hash or None, record.code_sha)


def code_note(record) -> str:
    """Beside a run trained by other code than this checkout's: `older code <sha>` when its policy's
    source files differ from today's, `uncommitted code <sha>` when they differ and it ran on a dirty
    tree (`, policy files <hash>`: two dirty trees at one commit are two codes), `code <sha> unknown
    here` when that cannot be told."""
    return code_origin(record).note


def current_code_rows(frame: pd.DataFrame) -> pd.DataFrame:
    """The rows of today's policy code, which pick the tasks methods share; all rows when none is."""
    return frame[frame.current_code] if frame.current_code.any() else frame


def join_notes(*notes: str) -> str:
    """A row's note from its parts (provenance, code), the empty ones left out."""
    return ", ".join(n for n in notes if n)


def run_note(record) -> str:
    """The note of one run on its own (the console's table): its provenance note and its code note."""
    return join_notes(provenance_note(record.policy_provenance), code_note(record))


def _task_episode_cap(record) -> int:
    """The protocol's episode cap of a run's task, from its suite config (ManiSkill's tasks name
    their own); the suite-level cap when the suite cannot be built here."""
    from harness.suites.base import SuiteConfig

    try:
        suite = registry.get("suites", record.identity.suite)(
            SuiteConfig.from_mapping(dict(record.suite_config), f"run {record.identity}"))
        return suite.episode_cap(record.identity.task)
    except HarnessError:
        return record.suite_config["max_episode_steps"]


def impossible_numbers(record) -> str | None:
    """Why a finished record's numbers cannot be true (a success rate that is not a finite number in
    [0, 1], a top-k below 1, a time that is negative or not finite), or None."""
    rates = {"success_top_k": record.success_top_k, "success_final": record.success_final,
             "success_untrained": record.success_untrained,
             **{f"evaluations[{i}].success_rate": e.success_rate for i, e in enumerate(record.evaluations)}}
    for key, value in rates.items():
        if value is not None and not (math.isfinite(value) and 0 <= value <= 1):
            return f"{key} is {value!r}, not a success rate in [0, 1]"
    if record.top_k is not None and record.top_k < 1:
        return f"top_k is {record.top_k!r}, not at least 1"
    timings = record.timings
    seconds = ("seconds_this_session", "cpu_seconds_this_session", "work_seconds", "work_cpu_seconds")
    for key, value in ({} if timings is None else {key: getattr(timings, key) for key in seconds}).items():
        if value is not None and not (math.isfinite(value) and value >= 0):
            return f"timings.{key} is {value!r}, not a duration"
    return None


def load_runs(runs_root: Path) -> pd.DataFrame:
    """One row per finished run (each record left out, as unfinished or failed, is named). Runs of one
    policy code (the same source hash) share one note, and so one table row, whichever commits they
    ran at: the note names the first commit they ran at (by start time) and counts the others, over
    the runs of that policy and budget in every suite."""
    rows = []
    for record, path in run_records(runs_root):
        if not record.finished_ok:
            print(f"note: {path} is left out: status {record.status!r}"
                  + ("" if record.status != "complete" else ", no top-k success"))
            continue
        impossible = impossible_numbers(record)
        if impossible:  # a hand-edited or corrupted record: skipped like an unreadable one, never averaged
            print(f"warning: skipping {path / 'run.json'}: {impossible}")
            continue
        identity, origin = record.identity, code_origin(record)
        rows.append({"suite": identity.suite, "group": record.group, "task": identity.task,
                     "policy": identity.policy, "budget": identity.budget, "seed": identity.seed,
                     "success": 100 * record.success_top_k, "top_k": record.top_k,
                     "untrained": np.nan if record.success_untrained is None else 100 * record.success_untrained,
                     "protocol_k": top_k_for_suite(record.suite_config.get("simulator", identity.suite)),
                     "evaluations": record.evaluations, "provenance_note": provenance_note(record.policy_provenance),
                     "code_status": origin.status, "code_version": origin.version,
                     "code_files_hash": origin.files_hash, "code_sha": origin.sha,
                     "current_code": not origin.status, "started": record.started,
                     "episodes": record.config.eval.episodes,
                     "episode_cap": record.config.eval.max_episode_steps or _task_episode_cap(record),
                     "vision": record.vision, "layouts": record.layouts,
                     **_run_cost(record), "path": str(path)})
    frame = pd.DataFrame(rows)
    if frame.empty:
        return frame
    frame = _latest_of_repeated_seeds(frame)

    def first_commit_and_count(group: pd.DataFrame) -> str:
        shas = list(dict.fromkeys(group.sort_values("started", kind="stable").code_sha))
        return shas[0] + (f" +{len(shas) - 1}" if len(shas) > 1 else "")

    keys = ["policy", "budget", "code_status", "code_version"]
    named = frame.groupby(keys, sort=False)[["started", "code_sha"]].apply(first_commit_and_count).rename("commits")
    commits = frame.join(named, on=keys).commits
    frame["note"] = [join_notes(provenance, _code_note(status, sha, files_hash)) for provenance, status, sha, files_hash
                     in zip(frame.provenance_note, frame.code_status, commits, frame.code_files_hash, strict=True)]
    return frame


def _run_cost(record) -> dict[str, float]:
    """A finished run's wall and CPU seconds over all its sessions: its recorded work (training and
    evaluations), else, for a record older than that field that ran in one session, that session's
    (set-up included); NaN where neither is known. One session: no resume recorded, and its start
    and finish no further apart than that session's time and some set-up (records from before
    `resumed_at_epochs` name no resume)."""
    timings = record.timings
    if timings is None:
        return {"wall_seconds": np.nan, "cpu_seconds": np.nan}
    span = ((datetime.fromisoformat(record.finished) - datetime.fromisoformat(record.started)).total_seconds()
            if record.started and record.finished else float("inf"))  # no times: not known to be one session
    one_session = not record.resumed_at_epochs and span <= timings.seconds_this_session + ONE_SESSION_SLACK_SECONDS
    cost = {}
    for key, work, session in (("wall_seconds", timings.work_seconds, timings.seconds_this_session),
                               ("cpu_seconds", timings.work_cpu_seconds, timings.cpu_seconds_this_session)):
        value = work if work is not None else session if one_session else None
        cost[key] = np.nan if value is None else value
    return cost


def cost_table(runs: pd.DataFrame, suite: str) -> pd.DataFrame:
    """What each of our rows cost on `suite`: its runs, their total wall and CPU hours, and the mean
    per run; a total over fewer runs than the row has says how many it counts."""
    rows = {}
    for key, group in runs[runs.suite == suite].groupby(["policy", "budget", "note"], sort=False):
        cells = {"runs": str(len(group))}
        for column, name in (("wall_seconds", "wall"), ("cpu_seconds", "CPU")):
            known = group[column].dropna()
            counted = "" if len(known) == len(group) else f" ({len(known)} of {len(group)} runs measured)"
            cells[f"{name} (h)"] = (f"{known.sum() / 3600:.2f}" if len(known) else "—") + counted
            cells[f"{name} per run (min)"] = f"{known.mean() / 60:.1f}" if len(known) else "—"
        rows[method_key(*key)] = cells
    return pd.DataFrame.from_dict({k: rows[k] for k in ordered(rows)}, orient="index")


def _latest_of_repeated_seeds(frame: pd.DataFrame) -> pd.DataFrame:
    """One run per seed of a row: a seed run twice by the same policy code (two copies of a record, a
    rerun in another folder) would otherwise count twice in its mean. The later run is kept, and each
    one left out is named."""
    identity = ["suite", "task", "policy", "budget", "seed", "code_status", "code_version"]
    ordered = frame.sort_values("started", kind="stable")
    repeated = ordered.duplicated(identity, keep="last")
    kept = ordered[~repeated].set_index(identity).path
    for _, row in ordered[repeated].iterrows():
        print(f"warning: {row.path} repeats seed {row.seed} of {row.policy} on {row.suite}/{row.task} "
              f"({row.budget}); the report uses the later run, {kept[tuple(row[identity])]}")
    return frame[~frame.index.isin(ordered[repeated].index)]


def aggregate(runs: pd.DataFrame) -> pd.DataFrame:
    rows = []
    keys = ["suite", "group", "task", "policy", "budget", "note"]
    for (suite, group, task, policy, budget, note), df in runs.groupby(keys, sort=False):
        mean, std = across_seeds(df["success"].tolist())
        std = std if len(df) > 1 else np.nan  # one seed has no spread to show
        rows.append({"suite": suite, "group": group, "task": task, "policy": policy, "budget": budget, "note": note,
                     "method": method_key(policy, budget, note), "source": "ours", "success_mean": mean,
                     "success_std": std, "n_seeds": len(df), "untrained_mean": df["untrained"].mean(),
                     "current_code": bool(df.current_code.all())})
    return pd.DataFrame(rows)


def paper_rows(suites: list[str]) -> pd.DataFrame:
    table = paper.load("results_per_task")
    benchmarks = {paper.BENCHMARK_OF_SUITE[s]: s for s in suites if s in paper.BENCHMARK_OF_SUITE}
    table = table[table.benchmark.isin(benchmarks)]
    return pd.DataFrame({
        "suite": table.benchmark.map(benchmarks), "group": table.group.str.lower(), "task": table.task,
        "policy": table.method.map(lambda m: POLICY_OF_METHOD.get(m, m)), "budget": "paper",
        "method": table.method.map(lambda m: RowKey(m, "paper")), "source": "paper",
        "success_mean": table.success_rate.astype(float),
        "success_std": np.nan, "n_seeds": 3, "untrained_mean": np.nan, "current_code": True})


def _styled_latex(cells: pd.DataFrame, means: pd.DataFrame, caption: str, label: str) -> str:
    """booktabs LaTeX; the best mean of each column is bold, separately among ours and the paper's."""
    sources = [row_source(row) for row in cells.index]
    means = means.reindex(index=cells.index, columns=cells.columns)
    labels = [row_label(row) for row in cells.index]
    cells = cells.set_axis(labels, axis=0).rename_axis(index=None)
    means = means.set_axis(labels, axis=0).rename_axis(index=None)

    def bold_best(_: pd.DataFrame) -> pd.DataFrame:
        css = pd.DataFrame("", index=cells.index, columns=cells.columns)
        for source in ("ours", "paper"):
            block = means[[s == source for s in sources]]
            for column in block.columns:
                if block[column].notna().any():
                    best = block[column].max()
                    for idx in block.index[block[column] == best]:
                        css.loc[idx, column] = "font-weight: bold;"
        return css

    styler = cells.style.apply(bold_best, axis=None).format(escape="latex")
    styler = styler.format_index(escape="latex", axis=0).format_index(escape="latex", axis=1)
    latex = styler.to_latex(hrules=True, convert_css=True, caption=caption, label=label, position="ht",
                            column_format="l" + "c" * len(cells.columns))
    if len(cells.columns) > 6:  # wide tables shrink to the line width instead of running off the page
        latex = latex.replace("\\begin{tabular}", "\\resizebox{\\linewidth}{!}{\\begin{tabular}").replace(
            "\\end{tabular}", "\\end{tabular}}")
    return latex.replace("±", r"$\pm$").replace("—", "---").replace("Δ", r"$\Delta$").replace("†", r"\dag{}")


def labelled(table: pd.DataFrame) -> pd.DataFrame:
    """The table with its rows' labels as a `method` column (Markdown, CSV, console)."""
    return table.set_axis([row_label(row) for row in table.index], axis=0).rename_axis("method").reset_index()


def console_view(cells: pd.DataFrame, means: pd.DataFrame) -> pd.DataFrame:
    """A table as the console shows it: only the columns some row of ours fills, and the rows with
    a number in them (the LaTeX and Markdown files keep the paper's shape)."""
    means = means.reindex(index=cells.index, columns=cells.columns)
    ours = [row_source(row) == "ours" for row in cells.index]
    columns = [c for c in cells.columns if means.loc[ours, c].notna().any()]
    rows = means[columns].notna().any(axis=1) if columns else pd.Series(False, index=cells.index)
    return cells.loc[rows, columns]


def per_task_table(long: pd.DataFrame, suite: str) -> tuple[pd.DataFrame, pd.DataFrame]:
    ours = long[(long.suite == suite) & (long.source == "ours")]
    tasks = list(dict.fromkeys(ours.task))
    subset = long[(long.suite == suite) & long.task.isin(tasks)]
    means = subset.pivot_table(index="method", columns="task", values="success_mean", aggfunc="first")
    stds = subset.pivot_table(index="method", columns="task", values="success_std", aggfunc="first", dropna=False)
    means = means.reindex(index=ordered(means.index), columns=tasks)
    stds = stds.reindex(index=means.index, columns=tasks)
    seeds = subset.pivot_table(index="method", columns="task", values="n_seeds", aggfunc="first")
    seeds = seeds.reindex(index=means.index, columns=tasks).where(
        pd.Series([row_source(m) == "ours" for m in means.index], index=means.index), axis=0)
    most = seeds.max().max()
    cells = pd.DataFrame({t: [format_cell(m, s, n, most) for m, s, n in zip(means[t], stds[t], seeds[t], strict=True)]
                          for t in tasks}, index=means.index)
    return cells, means


def summary_table(long: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Mean over each group's tasks that have our runs, and the average ± std over those tasks.
    Methods only: ablation variants belong to their own tables."""
    from harness.budgets import variants

    long = long[~long.policy.isin(set(variants()))]
    ours_tasks = set(zip(long[long.source == "ours"].suite, long[long.source == "ours"].task, strict=True))
    subset = long[[(s, t) in ours_tasks for s, t in zip(long.suite, long.task, strict=True)]].copy()
    subset["column"] = subset.suite + " " + subset.group
    counts = subset.groupby("column").task.nunique()
    means = subset.pivot_table(index="method", columns="column", values="success_mean", aggfunc="mean")
    means.columns = [f"{c} ({counts[c]})" for c in means.columns]
    # Averages over the tasks every one of our methods of the current code has, so the rows average
    # the same tasks (a row of older code keeps "—" rather than narrowing every other row's tasks).
    ours = current_code_rows(subset[subset.source == "ours"])
    common = set.intersection(*(set(zip(g.suite, g.task, strict=True)) for _, g in ours.groupby("method")))
    shared = subset[[(s, t) in common for s, t in zip(subset.suite, subset.task, strict=True)]]
    complete = shared.groupby("method").task.nunique() == len(common)
    shared = shared[shared.method.map(complete).fillna(False).astype(bool)]
    # Table 1's aggregation: the mean of the group means ± their sample std across groups.
    group_means = shared.groupby(["method", "column"]).success_mean.mean()
    averages = {method: paper_average(means.values) for method, means in group_means.groupby(level="method")}
    average = pd.Series({m: a for m, (a, _) in averages.items()}, dtype=float)
    spread = pd.Series({m: s for m, (_, s) in averages.items()}, dtype=float)
    means = means.reindex(ordered(means.index))
    cells = means.apply(lambda col: col.map(lambda v: format_cell(v, np.nan)))
    n = len(common)
    cells[f"Average ({n})"] = [format_cell(average.get(m, np.nan), spread.get(m, np.nan)) for m in means.index]
    means[f"Average ({n})"] = average.reindex(means.index)
    # The paper's Table 1 as printed (all its tasks), beside our columns.
    table1 = paper.load("summary_table")
    table1.index = [RowKey(m, "paper") for m in table1.pop("method")]
    spread1 = table1.pop("Average std")
    average_column = next(c for c in table1.columns if c.startswith("Average"))
    table1 = table1.rename(columns={average_column: f"Table 1 {average_column}"})
    means = means.join(table1, how="outer").reindex(ordered(set(means.index) | set(table1.index)))
    extra = means[table1.columns].apply(lambda col: col.map(format_cell))
    printed = f"Table 1 {average_column}"
    extra[printed] = [format_cell(means.loc[m, printed], spread1.get(m, np.nan)) for m in means.index]
    cells = cells.reindex(means.index).fillna("—").join(extra)
    return cells, means


def method_styles(methods: list[str]) -> dict[str, dict]:
    """Colour, marker, dash and drawing order per method label, shared by every figure. Marker and
    dash differ per method as well as colour: two methods with the same evaluations (the first
    command's H3DP and DP can both read 0 then 40) would otherwise draw one line over the other.
    Drawn in the tables' order from the bottom up, the first method's solid line lies under the next
    one's dashes, so both stay visible where they coincide."""
    import matplotlib.pyplot as plt

    return {m: {"color": plt.cm.tab10(i % 10), "marker": ("o", "s", "^", "D", "v", "P", "X")[i % 7],
                "ls": ("-", "--", "-.", ":")[i % 4], "zorder": 3 + i} for i, m in enumerate(methods)}


def suite_methods(df: pd.DataFrame) -> list[str]:
    """The labels of the methods with runs in `df`, in the tables' order."""
    return [key.label() for key in
            ordered(method_key(*k) for k in dict.fromkeys(zip(df.policy, df.budget, df.note, strict=True)))]


def learning_curves(runs: pd.DataFrame, suite: str, out: Path) -> Path:
    """Success against epoch per task, mean ± std over seeds; where runs measured vision reliance,
    each task's panel has a reliance panel beside it (against training step)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    df = runs[runs.suite == suite]
    tasks = list(dict.fromkeys(df.task))
    with_vision = bool(df.vision.map(bool).any())
    per_task = 2 if with_vision else 1
    cols = min(4 // per_task, len(tasks))
    rows = int(np.ceil(len(tasks) / cols))
    fig, axes = plt.subplots(rows, cols * per_task, figsize=(max(7.0, 4.5 * cols * per_task), 3.4 * rows),
                             squeeze=False)
    methods = suite_methods(df)
    styles = method_styles(methods)
    panels = list(axes.flat)
    for index, task in enumerate(tasks):
        ax = panels[index * per_task]
        for (policy, budget, note), group in df[df.task == task].groupby(["policy", "budget", "note"]):
            curves = pd.DataFrame([{e.epoch: 100 * e.success_rate for e in evals}
                                   for evals in group.evaluations]).sort_index(axis=1)
            mean, std = curves.mean(), curves.std(ddof=0).fillna(0)
            label = method_key(policy, budget, note).label()
            ax.plot(mean.index, mean.values, ms=4, mfc="none", label=label, **styles[label])
            ax.fill_between(mean.index, mean - std, mean + std, color=styles[label]["color"], alpha=0.2)
            if with_vision:
                vision.draw_reliance(panels[index * per_task + 1], group, styles[label], label)
        ax.set_title(task)
        ax.set_xlabel("epoch")
        ax.set_ylabel("success (%)")
        ax.set_ylim(-3, 103)
        ax.grid(alpha=0.3)
        if with_vision:
            reliance = panels[index * per_task + 1]
            reliance.set_title(f"{task}: vision reliance")
            reliance.set_xlabel("training step")
            reliance.set_ylabel("(shuffled - true) / true loss")
            reliance.axhline(0, color="black", lw=0.8)
            reliance.grid(alpha=0.3)
    for ax in panels[len(tasks) * per_task:]:
        ax.axis("off")
    # One legend for the figure, below the panels, in the tables' method order.
    handles = {h.get_label(): h for ax in axes.flat for h in ax.get_lines() if not h.get_label().startswith("_")}
    fig.legend([handles[m] for m in methods if m in handles], [m for m in methods if m in handles],
               loc="lower center", ncol=min(4, len(methods)), fontsize=8, frameon=False)
    title = "evaluation success during training" + (" and vision reliance" if with_vision else "")
    fig.suptitle(f"{suite}: {title} (mean ± std over seeds)", fontsize=10)
    fig.tight_layout(rect=(0, 0.06 + 0.04 * ((len(methods) - 1) // 4), 1, 1))
    path = out / f"learning_curves_{suite}.png"
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=120, bbox_inches="tight"))  # the legend below stays inside
    plt.close(fig)
    return path


def _values(runs: pd.DataFrame, column: str) -> str:
    return " / ".join(str(v) for v in sorted(set(runs[column]))) if not runs.empty else "—"


def _top_k_phrase(runs: pd.DataFrame) -> str:
    """What the per-seed number is, for every (k, evaluation count) among the runs: a run with k or
    fewer evaluations is captioned as the mean of its evaluations, never as a top-k."""
    if runs.empty:
        return "mean of the 5 highest"
    def phrase(k: int, n: int, protocol_k: int) -> str:
        text = {"one": "the one", "all": f"the mean of all {n} (k={k} needs more)",
                "top": f"the mean of the {k} highest" if k > 1 else "the highest"}[top_k_kind(k, n)]
        return text + (f" (k={k}: the budget's, below the protocol's {protocol_k})" if k < protocol_k else "")

    counts = runs.evaluations.map(lambda evals: sum(e.epoch > 0 for e in evals))
    return " / ".join(sorted({phrase(k, n, p) for k, n, p in zip(runs.top_k, counts, runs.protocol_k, strict=True)}))


def _expert_csvs(runs_root: Path) -> dict[str, pd.DataFrame]:
    found = {}
    for folder in (REPO_ROOT / "results", runs_root):  # the runs root's own measurement wins
        for path in sorted(Path(folder).glob("expert_success_*.csv")):
            found[path.stem.removeprefix("expert_success_")] = pd.read_csv(path)
    return found


def _plain(caption: str) -> str:
    """A LaTeX caption as Markdown text."""
    caption = caption.replace("$\\pm$", "±").replace("---", "—").replace("\\dag", "†")
    for char in "&%$#_{}":
        caption = caption.replace("\\" + char, char)
    return caption.replace("\\textasciitilde{}", "~").replace("\\textasciicircum{}", "^")


class _Writer:
    """Writes each table as LaTeX + Markdown and remembers them for tables.tex / tables.md."""

    def __init__(self, out: Path, compare_paper: bool):
        self.out, self.compare_paper, self.written = out, compare_paper, []

    def table(self, name: str, cells: pd.DataFrame, means: pd.DataFrame, caption: str, paper_delta: bool = True):
        if self.compare_paper and paper_delta:
            cells = with_paper_delta(cells, means)
        markdown = to_markdown(labelled(cells))
        write_text_atomic(self.out / f"{name}.tex", _styled_latex(cells, means, caption, f"tab:{name}"))
        write_text_atomic(self.out / f"{name}.md", markdown)
        self.written.append((name, caption, markdown))

    def finish(self) -> None:
        inputs = "\n".join(f"\\input{{{name}.tex}}" for name, _, _ in self.written)
        document = ("\\documentclass{article}\n\\usepackage[landscape,margin=1.5cm]{geometry}\n"
                    "\\usepackage{booktabs}\n\\usepackage{graphicx}\n\\begin{document}\n"
                    f"{inputs}\n\\end{{document}}\n")
        write_text_atomic(self.out / "tables.tex", document)
        markdown = "\n".join(f"## {name}\n\n{_plain(caption)}\n\n{table}" for name, caption, table in self.written)
        write_text_atomic(self.out / "tables.md", markdown)


def not_run_here(suites: list[str]) -> str:
    """The caption's sentence on the paper tasks of these suites that cannot run on this installation,
    grouped by why (ManiSkill's deformable tasks, assets not downloaded), so an empty column says why."""
    reasons: dict[str, list[str]] = {}
    for name in suites:
        try:
            suite = registry.get("suites", name)()
        except HarnessError:
            continue
        for task in suite.paper_tasks:
            why = suite.task_unavailable(task)
            if why:
                reasons.setdefault(why, []).append(f"{name} {task}")
    return "".join(f" Not run here: {_latex_text(', '.join(tasks))} ({_latex_text(why)})."
                   for why, tasks in reasons.items())


def _latex_text(text: str) -> str:
    """Plain text (a reason, a path; no backslashes) made safe inside a LaTeX caption."""
    for char in "&%$#_{}":
        text = text.replace(char, "\\" + char)
    return text.replace("~", "\\textasciitilde{}").replace("^", "\\textasciicircum{}")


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
    writer = _Writer(out, compare_paper)
    suites = list(dict.fromkeys(runs.suite)) if not runs.empty else []
    ours = aggregate(runs) if not runs.empty else pd.DataFrame()
    long = pd.concat([ours, paper_rows(suites)], ignore_index=True)
    seeds = ", ".join(str(n) for n in sorted(set(ours.n_seeds))) if not ours.empty else "0"
    per_seed = PER_SEED.format(k=_top_k_phrase(runs), episodes=_values(runs, "episodes"),
                               cap=_values(runs, "episode_cap"))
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
            if runs[runs.suite == suite].vision.map(bool).any():
                cells, means = vision.vision_table(runs, suite, method_key)
                writer.table(f"vision_{suite}", cells, means, "Vision reliance (not a paper table): the final "
                             "weights' relative rise of the held-out loss when the visual input is shuffled "
                             "across windows (harness.evaluate.vision; ~0: the policy acts from proprioception "
                             "alone), mean $\\pm$ std over seeds, beside the runs' mean success. " + per_seed,
                             paper_delta=False)
            layout_figure = vision.success_by_layout(runs, suite, out, method_key,
                                                     method_styles(suite_methods(runs[runs.suite == suite])))
            if layout_figure is not None:
                written.append(layout_figure)
            # Not a paper table: what the runs behind it cost (Markdown only).
            write_text_atomic(out / f"cost_{suite}.md", to_markdown(labelled(cost_table(runs, suite))) + COST_NOTE)
            written.append(out / f"cost_{suite}.md")
    if ci:
        for suite in suites:
            written += _write_intervals(writer, runs, suite, out, f"{per_seed}; {NOTES}", older_code)
    if "expert" in names:
        csvs = _expert_csvs(runs_root)
        if csvs:
            cells, means = tables.expert_table(csvs)
            writer.table("expert", cells, means, "Expert success rates (\\%) measured here beside the paper's "
                         "(200 episodes each); `harness expert-success`.", paper_delta=False)
        else:
            print("expert: no expert_success_<suite>.csv (run `harness expert-success`); table skipped")
    for name in [n for n in names if n in tables.COMPARISONS]:
        spec = tables.COMPARISONS[name]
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


def _method_of(key: tuple[str, str, str]) -> RowKey:
    return method_key(*key)


def _write_intervals(writer: _Writer, runs: pd.DataFrame, suite: str, out: Path, protocol: str,
                     older_code: bool) -> list[Path]:
    """`--ci`: the suite's intervals table and probability-of-improvement figure for our methods (not
    ablation variants), and, where the suite has ablation variants, one more for the variants beside
    the methods they vary (`intervals_variants_<suite>`)."""
    from harness.budgets import variants

    in_suite = runs[runs.suite == suite]
    is_variant = in_suite.policy.isin(set(variants()))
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


def _write_interval_table(writer: _Writer, methods: pd.DataFrame, suite: str, kind: str, out: Path, protocol: str,
                          older_code: bool) -> list[Path]:
    """One intervals table and its figure over `methods`' runs (`kind`: "" for our methods, "variants"
    for ablation variants beside the methods they vary), over the tasks the current code's rows share;
    with `older_code`, rows of older code enter when they have runs on all of them. Every row, run and
    task left out is named."""
    name = f"{kind}_{suite}" if kind else suite
    what = "Ablation variants and the methods they vary" if kind else "Our methods"
    current = current_code_rows(methods)
    if not older_code:
        older = methods[~methods.index.isin(current.index)]
        for key in dict.fromkeys(zip(older.policy, older.budget, older.note, strict=True)):
            print(f"{name} intervals: left out {_method_of(key).label()}: not the current code "
                  "(--older-code lets it in)")
        methods = current
    scores = intervals.score_matrices(current, _method_of)
    if older_code:
        scores = intervals.score_matrices(methods, _method_of, scores.tasks)
    ran = {task: {_method_of(key).label() for key in zip(g.policy, g.budget, g.note, strict=True)}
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


def _empty_ours() -> pd.DataFrame:
    return pd.DataFrame(columns=["policy", "budget", "note", "task", "success_mean", "success_std"])
