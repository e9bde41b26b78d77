"""Does each policy use its visual input? The report's vision-reliance table, the reliance panels
beside the learning curves, and success by layout.

Vision reliance (harness.evaluate.vision) is the relative rise of a policy's held-out loss when its
visual input is shuffled across windows: ~0 for a policy that acts from proprioception alone,
exactly 0 for the blind control. A comparison of visual representations counts only where each
policy's reliance is clearly above 0.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from harness.atomic import write_atomic
from harness.report.panels import fit_below_title, task_grid
from harness.report.tables import ordered
from harness.runs import RunDir

# Success by layout: the layouts of a task split into this many bins of distance from the demos' mean.
LAYOUT_BINS = 4


def final_reliance(vision: list) -> float:
    """The reliance of a run's last probe (its final weights); NaN where it measured none."""
    return vision[-1].reliance if vision else np.nan


def _mean_cell(values: pd.Series, digits: int, sign: str = "+") -> tuple[str, float]:
    """A cell's text (mean ± population std over seeds, n) and its mean; `sign` "" for a quantity that
    is never negative."""
    spread = f" ± {values.std(ddof=0):.{digits}f}" if len(values) > 1 else ""
    return f"{values.mean():{sign}.{digits}f}{spread} (n={len(values)})", float(values.mean())


def methods_on_task(of_task: pd.DataFrame, method_key) -> list[tuple]:
    """One task's runs by method: (RowKey, its runs), in the tables' order."""
    groups = {method_key(*key): group for key, group in of_task.groupby(["policy", "budget", "note"], sort=False)}
    return [(key, groups[key]) for key in ordered(groups)]


def _task_table(df: pd.DataFrame, columns: list[str], method_key, cells_of) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Rows: (task, method) pairs, the tasks in the runs' order and within each our methods in the
    tables' order; columns: the measures (a few per task, so a row per task keeps the table narrow
    where a column per task and measure did not). `cells_of(the method's runs on the task)` gives
    {column: (text, mean)}. The cells' texts, and their means for the bold marks (best per task)."""
    rows, cells, means = [], [], []
    for task in dict.fromkeys(df.task):
        for key, group in methods_on_task(df[df.task == task], method_key):
            row = cells_of(group)
            if row:
                rows.append((task, key))
                cells.append({column: text for column, (text, _) in row.items()})
                means.append({column: mean for column, (_, mean) in row.items()})
    index = pd.MultiIndex.from_arrays([[task for task, _ in rows], [key for _, key in rows]], names=["task", "method"])
    cells_frame = pd.DataFrame(cells, index=index, columns=columns)
    means_frame = pd.DataFrame(means, index=index, columns=columns, dtype=float)
    return cells_frame.fillna("—"), means_frame


def _signed(value: float) -> str:
    """A reliance to 2 decimals with its sign; one that rounds to 0 is +0.00 (a probe's -0.0004 is
    noise, not a sign)."""
    return f"{round(value, 2) + 0.0:+.2f}"  # + 0.0 turns -0.0 into 0.0


# The vision table's column of each coarse-to-fine stage's reliance (H3DP's stage 1: f̂_1, the 1×1 scale).
BY_STAGE = "by stage (1 = coarsest)"


def vision_table(runs: pd.DataFrame, suite: str, method_key) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Rows: (task, method); the final vision reliance (mean ± std over seeds) beside the success it
    goes with, and, for a policy whose condition changes along the reverse process (H3DP's stages),
    the final reliance of each stage's timesteps, mean over seeds; only runs that measured reliance."""
    df = runs[(runs.suite == suite)].assign(reliance=lambda d: d.vision.map(final_reliance)).dropna(
        subset=["reliance"])

    def cells_of(runs_of_task: pd.DataFrame) -> dict:
        success = runs_of_task.success
        cells = {"reliance": _mean_cell(runs_of_task.reliance, 3),
                 "success (%)": (f"{success.mean():.1f}", float(success.mean()))}
        stages = [vision[-1].reliance_by_stage for vision in runs_of_task.vision]
        if stages[0] and all(len(s) == len(stages[0]) for s in stages):  # seeds of one policy share its stages
            cells[BY_STAGE] = (" / ".join(_signed(v) for v in np.mean(stages, axis=0)), np.nan)
        return cells

    cells, means = _task_table(df, ["reliance", "success (%)", BY_STAGE], method_key, cells_of)
    if (cells[BY_STAGE] == "—").all():  # no policy with stages: no column of dashes
        cells, means = cells.drop(columns=BY_STAGE), means.drop(columns=BY_STAGE)
    return cells, means


def reliance_by_epoch_table(runs: pd.DataFrame, suite: str, method_key) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Rows: (task, method); its seeds (runs, one a seed) and training steps per epoch, then per
    evaluation epoch (the epochs at which some run of the suite was both evaluated and probed) the
    reliance of every run probed then, mean ± std over them ((n=N) where fewer than its seeds were):
    when each method began to read its images. No cell is marked best (a higher reliance is not a
    better policy)."""
    df = runs[(runs.suite == suite) & runs.vision.map(bool)]
    probed = [{probe.epoch: probe for probe in vision} for vision in df.vision]
    evaluated = [{e.epoch for e in evaluations} for evaluations in df.evaluations]
    epochs = sorted(set().union(*(set(p) & e for p, e in zip(probed, evaluated, strict=True))))
    df = df.assign(probed=probed)

    def cells_of(runs_of_task: pd.DataFrame) -> dict:
        seeds = len(runs_of_task)
        per_epoch = {probe.step // probe.epoch for p in runs_of_task.probed for probe in p.values() if probe.epoch}
        cells = {"seeds": (str(seeds), np.nan),
                 "steps per epoch": (" / ".join(str(n) for n in sorted(per_epoch)) or "—", np.nan)}
        for epoch in epochs:
            values = pd.Series([p[epoch].reliance for p in runs_of_task.probed if epoch in p], dtype=float)
            if not values.empty:
                spread = f" ± {values.std(ddof=0):.2f}" if len(values) > 1 else ""
                fewer = f" (n={len(values)})" if len(values) < seeds else ""
                cells[f"epoch {epoch}"] = (f"{_signed(values.mean())}{spread}{fewer}", np.nan)  # no bold mark
        return cells

    return _task_table(df, ["seeds", "steps per epoch", *(f"epoch {epoch}" for epoch in epochs)], method_key,
                       cells_of)


# The order of the inputs' columns; a policy's key is placed by its first prefix here (DP3's
# point_cloud_ideal or point_cloud_no_ideal by point_cloud).
INPUT_ORDER = ("rgb", "depth", "point_cloud", "proprio")


def _input_rank(key: str) -> tuple[int, str]:
    return next((i for i, prefix in enumerate(INPUT_ORDER) if key.startswith(prefix)), len(INPUT_ORDER)), key


def input_table(runs: pd.DataFrame, suite: str, method_key) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Rows: (task, method); per input, the final weights' reliance with that input alone shuffled
    (`harness analyze reliance`), mean ± std over seeds; only runs that were analysed."""
    df = runs[(runs.suite == suite) & runs.inputs.notna()]
    keys = sorted({row.keys[0] for i in df.inputs for row in i.rows if len(row.keys) == 1}, key=_input_rank)

    def cells_of(runs_of_task: pd.DataFrame) -> dict:
        cells = {}
        for key in keys:
            values = pd.Series([i.reliance_on(key) for i in runs_of_task.inputs], dtype=float).dropna()
            if not values.empty:
                cells[key] = _mean_cell(values, 2)
        return cells

    return _task_table(df, keys, method_key, cells_of)


# The offline fit's columns: ActionFit field, column name.
FIT_COLUMNS = (("training_policy", "training"), ("training_mean_action", "mean action (training)"),
               ("held_out_policy", "unseen"), ("held_out_shuffled", "unseen, images shuffled"),
               ("held_out_mean_action", "mean action (unseen)"))


def fit_table(runs: pd.DataFrame, suite: str, method_key) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Rows: (task, method); the final weights' executed-action error on training demos and a
    constant mean action's there, then on unseen layouts, on unseen layouts with the images shuffled,
    and the mean action's there (`harness analyze fit`), mean ± std over the seeds analysed. No cell is marked best (the
    means returned are empty): the shuffled column's larger error is the policy reading its images,
    not a worse fit, and the mean action's is a reference."""
    df = runs[(runs.suite == suite) & runs.fit.notna()]

    def cells_of(runs_of_task: pd.DataFrame) -> dict:
        cells = {}
        for field_name, name in FIT_COLUMNS:
            values = pd.Series([getattr(fit, field_name) for fit in runs_of_task.fit], dtype=float).dropna()
            if not values.empty:
                cells[name] = _mean_cell(values, 3, sign="")
        return cells

    cells, means = _task_table(df, [name for _, name in FIT_COLUMNS], method_key, cells_of)
    return cells, pd.DataFrame(index=means.index, columns=means.columns, dtype=float)


RUNS_NOTE = ("\nOne row per finished run (the report's rows average these over seeds): its top-k success, its "
             "trained evaluations, its final vision reliance (— without a probe), its offline fit's executed-action "
             "error on training / unseen demos (`harness analyze fit`; — where not measured), its wall and CPU "
             "minutes over every session, as in cost_<suite>.md (— where its record cannot tell), the commit it "
             "trained at, and its folder under the runs root.\n")


def run_table(runs: pd.DataFrame, suite: str, method_key, runs_root: Path) -> pd.DataFrame:
    """Every finished run of `suite`, a row each: task, method, seed, then what it scored, read, fit
    and cost, and where its record is; tasks in the runs' order, methods in the tables' order."""
    df = runs[runs.suite == suite]
    rows = []
    for task in dict.fromkeys(df.task):
        for key, group in methods_on_task(df[df.task == task], method_key):
            for run in group.sort_values("seed").itertuples():
                fit = run.fit
                rows.append({
                    "task": task, "method": key.label(), "seed": run.seed, "success (%)": f"{run.success:.1f}",
                    "evaluations": sum(e.epoch > 0 for e in run.evaluations),
                    "reliance": _number(final_reliance(run.vision), "+.3f"),
                    # a run trained without the probe has no held-out windows, so no unseen error
                    "offline fit: training / unseen": "—" if fit is None
                    else f"{_number(fit.training_policy, '.3f')} / {_number(fit.held_out_policy, '.3f')}",
                    "wall (min)": _number(run.wall_seconds / 60, ".1f"),
                    "CPU (min)": _number(run.cpu_seconds / 60, ".1f"),
                    "code": run.code_sha, "run": Path(os.path.relpath(run.path, runs_root)).as_posix()})
    return pd.DataFrame(rows)


def _number(value: float | None, spec: str) -> str:
    """A cell of `value` in `spec`; "—" for None or NaN."""
    return "—" if value is None or np.isnan(value) else format(value, spec)


def draw_reliance(ax, group: pd.DataFrame, style: dict, label: str) -> None:
    """One method's reliance against training step on a task's panel: mean ± std over its seeds."""
    curves = pd.DataFrame([{probe.step: probe.reliance for probe in vision} for vision in group.vision if vision])
    if curves.empty:
        return
    curves = curves.sort_index(axis=1)
    mean, std = curves.mean(), curves.std(ddof=0).fillna(0)
    ax.plot(mean.index, mean.values, ms=4, mfc="none", label=label, **style)
    ax.fill_between(mean.index, mean - std, mean + std, color=style["color"], alpha=0.2)


def layout_success(run_path: str, layouts) -> pd.DataFrame:
    """Per evaluation layout of one run: its distance from the demos' mean (cm) and its success rate
    over the run's trained evaluations (every one of them runs the same layouts)."""
    by_seed = {layout.seed: np.linalg.norm(np.subtract(layout.object_position, layouts.demo_mean))
               for layout in layouts.evaluation}
    outcomes: dict[int, list[bool]] = {}
    for evaluation in RunDir(Path(run_path)).evaluations():
        if evaluation.epoch > 0:
            for episode in evaluation.result.episodes:
                if episode.seed in by_seed:
                    outcomes.setdefault(episode.seed, []).append(episode.success)
    return pd.DataFrame([{"distance_cm": 100 * by_seed[seed], "success": 100 * float(np.mean(values))}
                         for seed, values in outcomes.items()])


def success_by_layout(runs: pd.DataFrame, suite: str, out: Path, method_key, styles: dict) -> Path | None:
    """Per task, each method's success against how far the episode's task object lies from the
    training demonstrations' mean position: dots per (run, layout), a line through the binned means.
    None when no run of the suite recorded its layouts."""
    df = runs[(runs.suite == suite) & runs.layouts.notna()]
    if df.empty:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(df.task))
    fig, panels = task_grid(len(tasks), 1, (5.0, 3.6))
    for ax, task in zip(panels, tasks, strict=False):
        points = {key: pd.concat([layout_success(row.path, row.layouts) for row in group.itertuples()])
                  for key, group in methods_on_task(df[df.task == task], method_key)}
        distances = pd.concat(points.values()).distance_cm
        edges = np.unique(np.quantile(distances, np.linspace(0, 1, LAYOUT_BINS + 1)))
        for key in points:
            label = key.label()
            frame = points[key]
            style = styles.get(label, {"color": "grey", "marker": "o", "ls": "-"})
            ax.scatter(frame.distance_cm, frame.success, s=8, alpha=0.25, color=style["color"])
            bins = pd.cut(frame.distance_cm, edges, include_lowest=True)
            binned = frame.groupby(bins, observed=True).agg(distance=("distance_cm", "mean"),
                                                            success=("success", "mean"))
            ax.plot(binned.distance, binned.success, ms=5, mfc="none", label=label, **style)
        ax.set_title(task)
        ax.set_xlabel("task object's distance from the demos' mean position (cm)")
        ax.set_ylabel("success (%)")
        ax.set_ylim(-3, 103)
        ax.grid(alpha=0.3)
    drawn = {h.get_label(): h for ax in panels for h in ax.get_lines()}
    handles = {label: drawn[label] for label in [*styles, *drawn] if label in drawn}  # the tables' order
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=min(3, len(handles)), fontsize=8,
               frameon=False)
    fig.suptitle(f"{suite}: success by layout (dots: a run's layout over its trained evaluations; lines: "
                 f"{LAYOUT_BINS} distance bins)", fontsize=10)
    fit_below_title(fig, legend_inches=0.3 + 0.15 * ((len(handles) - 1) // 3))
    path = out / f"success_by_layout_{suite}.png"
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=120, bbox_inches="tight"))
    plt.close(fig)
    return path
