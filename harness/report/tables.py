"""The paper's comparison tables as report targets: which of our runs fill each row, and the
paper's numbers as reference rows.

A comparison table has rows named as in the paper, each filled from the first of its policies
(or variants) that has finished runs, and columns = the paper's tasks for that table followed by
any other task we ran those policies on. A cell without a run shows "—". `Average` of our rows is
the mean over the tasks all our filled rows share (so they compare); of the paper's rows, the
paper's own average where it prints one. `with_paper_delta` adds `Δ paper`, our mean minus the
paper's over the tasks both have.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from harness import registry
from harness.errors import HarnessError
from harness.report import paper
from harness.report.comparisons import ComparisonSpec

METHOD_NAMES = {"h3dp": "H3DP", "dp": "DP", "dp_depth": "DP (w/ depth)", "dp3": "DP3", "carp": "CARP",
                "dp_dinov2": "DP-DINOv2"}


@dataclass(frozen=True, order=True)
class RowKey:
    """A table row's identity: a method as the paper names it, whose numbers (ours at a budget, with
    a provenance note such as "random init", or the paper's). Tables are indexed by RowKeys; the
    label is rendered only when a table is written."""

    name: str
    source: str  # ours | paper
    budget: str = ""
    note: str = ""

    def label(self) -> str:
        if self.source == "paper":
            return f"{self.name} (paper)"
        return f"{self.name}{' (' + self.note + ')' if self.note else ''} [ours, {self.budget}]"

    def paper(self) -> RowKey:
        """The paper's row this row of ours compares with."""
        return RowKey(self.name, "paper")


POLICY_OF_METHOD = {name: policy for policy, name in METHOD_NAMES.items()}


def method_key(policy: str, budget: str, note: str = "") -> RowKey:
    """Our row of a policy or ablation variant at a budget."""
    from harness.budgets import variants

    name = METHOD_NAMES.get(policy) or variants().get(policy, {}).get("label", policy)
    return RowKey(name, "ours", budget, note)


def method_of(key: tuple[str, str, str]) -> RowKey:
    """`method_key` of a (policy, budget, note) group key, as the report's groupings give them."""
    return method_key(*key)


def row_label(index) -> str:
    """Any table index entry as text (RowKeys rendered; task or setting names as they are)."""
    return index.label() if isinstance(index, RowKey) else str(index)


def row_source(index) -> str:
    return index.source if isinstance(index, RowKey) else "ours"


def ordered(keys) -> list:
    """Ours before the paper's; within each, the paper's method order (H3DP, DP, DP w/ depth, DP3,
    ...), then other rows (variants) by label."""
    canonical = list(METHOD_NAMES.values())

    def key(row: RowKey) -> tuple:
        return (row.source == "paper", canonical.index(row.name) if row.name in canonical else len(canonical),
                row.label())

    return sorted(keys, key=key)


def paper_long(spec: ComparisonSpec) -> tuple[pd.DataFrame, dict[str, float]]:
    """The paper's rows of one table as (method, task, success) and its printed averages, if any."""
    table = paper.load(spec.paper_file)
    table = table[table.table == spec.paper_table]
    if spec.paper_file == "ablations":
        averages = dict(zip(table.variant, table.average.astype(float), strict=True))
        long = table.drop(columns=["table", "average"]).melt(id_vars="variant", var_name="task",
                                                             value_name="success")
        return long.rename(columns={"variant": "method"}), averages
    return table.rename(columns={"success_rate": "success"})[["method", "task", "success"]], {}


def comparison_table(spec: ComparisonSpec, ours: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """`ours`: aggregated runs (policy, budget, note, task, success_mean, success_std) ->
    (cells as text, means for highlighting); rows ours per budget, then the paper's."""
    reference, printed_average = paper_long(spec)
    policies = {p for _, ps in spec.rows for p in ps}
    mine = ours[ours.policy.isin(policies)]
    tasks = list(dict.fromkeys(reference.task)) + [t for t in dict.fromkeys(mine.task) if t not in set(reference.task)]
    budgets = list(dict.fromkeys(mine.budget)) or ["cpu"]
    most_seeds = mine.n_seeds.max() if "n_seeds" in mine and not mine.empty else np.nan
    cell_rows, mean_rows, labels = [], [], []
    for budget in budgets:
        for label, candidates in spec.rows:
            chosen = next((p for p in candidates if ((mine.policy == p) & (mine.budget == budget)).any()), None)
            runs = mine[(mine.policy == chosen) & (mine.budget == budget)]
            # A task with seeds of the current code and of older code (a note) shows the current
            # code's; the row keeps the note of any older code it still shows.
            runs = runs.sort_values("note", key=lambda notes: notes != "", kind="stable")
            runs = runs.drop_duplicates("task").set_index("task")
            note = next((n for n in runs.note if n), "")
            means = {t: runs.success_mean.get(t, np.nan) for t in tasks}
            stds = {t: runs.success_std.get(t, np.nan) for t in tasks}
            labels.append(RowKey(label, "ours", budget, note))
            mean_rows.append(means)
            seeds = runs.n_seeds if "n_seeds" in runs else pd.Series(dtype=float)
            cell_rows.append({t: format_cell(means[t], stds[t], seeds.get(t, np.nan), most_seeds) for t in tasks})
    # Our rows average the tasks all our filled rows share, so their averages compare.
    filled = [row for row in mean_rows if any(not np.isnan(v) for v in row.values())]
    common = [t for t in tasks if filled and all(not np.isnan(row[t]) for row in filled)]
    for means, cells in zip(mean_rows, cell_rows, strict=True):
        average = _mean(means[t] for t in common) if common and not np.isnan(means[common[0]]) else np.nan
        means["Average"], cells["Average"] = average, format_cell(average)
    for label, _ in spec.rows:
        paper_row = reference[reference.method == label].set_index("task").success.astype(float)
        if paper_row.empty:
            continue
        means = {t: paper_row.get(t, np.nan) for t in tasks}
        average = printed_average.get(label, _mean(paper_row.values))
        labels.append(RowKey(label, "paper"))
        mean_rows.append({**means, "Average": average})
        cell_rows.append({**{t: format_cell(means[t]) for t in tasks}, "Average": format_cell(average)})
    return pd.DataFrame(cell_rows, index=labels), pd.DataFrame(mean_rows, index=labels)


def with_paper_delta(cells: pd.DataFrame, means: pd.DataFrame) -> pd.DataFrame:
    """Add `Δ paper`: per row of ours, its mean minus the paper's same-named row over the columns
    (tasks or groups, not averages) both have."""
    columns = [c for c in means.columns if not str(c).startswith("Average")]
    deltas = []
    for row in cells.index:
        if not isinstance(row, RowKey) or row.source == "paper" or row.paper() not in means.index:
            deltas.append("—")
            continue
        both = means.loc[[row, row.paper()], columns].dropna(axis=1)
        deltas.append(_signed((both.loc[row] - both.loc[row.paper()]).mean()) if both.shape[1] else "—")
    return cells.assign(**{"Δ paper": deltas})


def expert_table(expert_csvs: dict[str, pd.DataFrame]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Expert success measured here (`harness expert-success` CSVs, per suite) beside the paper's."""
    reference = paper.load("expert_success")
    rows = []
    for suite, table in expert_csvs.items():
        benchmark = _benchmark(suite)
        paper_rate = reference[reference.benchmark == benchmark].set_index("task").success_rate
        for row in table.to_dict("records"):
            rows.append({"suite": suite, "group": row["group"], "task": row["task"], "attempts": int(row["attempts"]),
                         # CSVs written before experts described themselves have no `expert` column.
                         "expert": "" if pd.isna(row.get("expert", "")) else str(row.get("expert", "")),
                         "ours": float(row["ours_%"]), "paper": float(paper_rate.get(row["task"], np.nan))})
    df = pd.DataFrame(rows)
    df["Δ"] = df["ours"] - df["paper"]
    # A suite whose one group bears its name (Adroit) is named once.
    index = [f"{r.suite}{'' if r.group == r.suite else ' ' + r.group}: {r.task}" for r in df.itertuples()]
    means = pd.DataFrame({"ours": df["ours"].values, "paper": df["paper"].values}, index=index)
    cells = pd.DataFrame({"expert": df["expert"].values, "attempts": df["attempts"].astype(str).values,
                          "ours": df["ours"].map(format_cell).values, "paper": df["paper"].map(format_cell).values,
                          "Δ": df["Δ"].map(_signed).values}, index=index)
    cells.loc["mean"] = ["", "", format_cell(df["ours"].mean()), format_cell(df["paper"].mean()),
                         _signed(df["Δ"].mean())]
    means.loc["mean"] = [df["ours"].mean(), df["paper"].mean()]
    return cells, means


def _benchmark(suite: str) -> str:
    """The paper's benchmark a suite's YAML names; the suite's own name where it names none or cannot
    be built here."""
    try:
        return registry.get("suites", suite)().config.benchmark or suite
    except HarnessError:
        return suite


def inference_table(bench: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """`harness bench inference` rows (policy x mode) beside the paper's FPS (simulation and real world)."""
    reference = paper.load("inference_speed")
    sim = reference[reference.setting == "simulation"].set_index("method").fps
    real = reference[reference.setting == "real_world"].set_index("method").fps
    order = sorted(dict.fromkeys(bench.policy), key=lambda p: list(METHOD_NAMES).index(p) if p in METHOD_NAMES else 99)
    fps = bench.pivot_table(index="policy", columns="mode", values="fps", aggfunc="first").reindex(order)
    latency = bench.pivot_table(index="policy", columns="mode", values="inference_ms", aggfunc="first").reindex(order)
    names = [METHOD_NAMES.get(p, p) for p in fps.index]
    modes = [m for m in ("sync", "async", "async+te0.01") if m in fps.columns]
    means = pd.DataFrame({f"FPS {m} [ours]": fps[m].values for m in modes}, index=names)
    cells = means.apply(lambda column: column.map(format_cell))
    if "sync" in fps.columns and "async" in fps.columns:
        cells["async / sync"] = (fps["async"] / fps["sync"]).map(lambda v: f"{v:.2f}x").values
    cells["inference ms [ours]"] = latency["sync"].map(lambda v: f"{v:.1f}").values
    env_ms = bench.pivot_table(index="policy", values="env_step_ms", aggfunc="first")["env_step_ms"]
    cells["env only FPS [ours]"] = (1000.0 / env_ms.reindex(fps.index)).map(format_cell).values  # the upper bound
    cells["FPS sim (paper)"] = [format_cell(sim.get(n, np.nan)) for n in names]
    cells["FPS real (paper)"] = [format_cell(real.get(n, np.nan)) for n in names]
    async_paper = real.get("H3DP (asynchronous)", np.nan)
    cells["FPS real async (paper)"] = [format_cell(async_paper) if n == "H3DP" else "—" for n in names]
    return cells, means


def _mean(values) -> float:
    values = [v for v in values if not pd.isna(v)]
    return float(np.mean(values)) if values else np.nan


def format_cell(mean: float, std: float = np.nan, seeds: float = np.nan, most_seeds: float = np.nan) -> str:
    """A table cell: mean ± std, and (n=N) when it has fewer seeds than the table's fullest cell."""
    if pd.isna(mean):
        return "—"
    cell = f"{mean:.1f}" if pd.isna(std) else f"{mean:.1f} ± {std:.1f}"
    return cell + (f" (n={int(seeds)})" if seeds < most_seeds else "")


def _signed(value: float) -> str:
    return "—" if pd.isna(value) else f"{value:+.1f}"
