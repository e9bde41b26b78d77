"""The report's figures: learning curves per suite (with a vision-reliance panel beside each task's
where runs measured it), in one style per method shared by every figure."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from harness.atomic import write_atomic
from harness.report import vision
from harness.report.panels import fit_below_title, task_grid
from harness.report.tables import METHOD_NAMES, RowKey, method_key, ordered

MARKERS = ("o", "s", "^", "D", "v", "P", "X")
DASHES = ("-", "--", "-.", ":")


def method_styles(methods: list[RowKey]) -> dict[str, dict]:
    """Colour, marker, dash and drawing order per method label, shared by every figure. Each method
    keeps one colour in every report, whichever others it is drawn beside: a method of the paper its
    place among METHOD_NAMES in tab10, a variant its place in variants.yaml in the palette after them (so two
    variants share a colour only when they lie a palette's length apart there); anything else grey.
    Marker and dash differ per row as well: two rows with the same evaluations (the first command's
    H3DP and DP can both read 0 then 40), or one method at two budgets, would otherwise draw one line
    over the other. Drawn in the tables' order from the bottom up, the first row's solid line lies
    under the next one's dashes, so both stay visible where they coincide."""
    import matplotlib.pyplot as plt

    from harness.budgets import variants

    canonical = list(METHOD_NAMES.values())
    variant_labels = [variant.get("label", name) for name, variant in variants().items()]
    palette = [plt.cm.tab10(i) for i in range(len(canonical), 10)] + [plt.cm.Dark2(i) for i in range(8)]

    def colour(name: str):
        if name in canonical:
            return plt.cm.tab10(canonical.index(name))
        if name in variant_labels:
            return palette[variant_labels.index(name) % len(palette)]
        return "grey"

    return {m.label(): {"color": colour(m.name), "marker": MARKERS[i % len(MARKERS)],
                        "ls": DASHES[i % len(DASHES)], "zorder": 3 + i} for i, m in enumerate(methods)}


def suite_methods(df: pd.DataFrame) -> list[RowKey]:
    """The methods with runs in `df`, in the tables' order."""
    return ordered(method_key(*k) for k in dict.fromkeys(zip(df.policy, df.budget, df.note, strict=True)))


def success_axis_top(highest: float) -> float:
    """The top of every success panel of a figure: the next 10% above its highest mean + std (at
    least 10%, at most 100%), one for all panels so they compare at a glance. A study whose policies
    succeed below 20% drawn on 0-100% shows nothing but flat lines at the bottom."""
    return float(min(100, max(10, 10 * math.ceil((highest + 1) / 10))))


def learning_curves(runs: pd.DataFrame, suite: str, out: Path) -> Path:
    """Success against epoch per task, mean ± std over seeds, on one success axis for every panel
    (success_axis_top); where runs measured vision reliance, each task's panel has a reliance panel
    beside it (against training step)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    df = runs[runs.suite == suite]
    tasks = list(dict.fromkeys(df.task))
    with_vision = bool(df.vision.map(bool).any())
    per_task = 2 if with_vision else 1
    fig, panels = task_grid(len(tasks), per_task, (4.5, 3.4), min_width=7.0)
    methods = suite_methods(df)
    styles = method_styles(methods)
    highest = 0.0
    for index, task in enumerate(tasks):
        ax = panels[index * per_task]
        for (policy, budget, note), group in df[df.task == task].groupby(["policy", "budget", "note"]):
            curves = pd.DataFrame([{e.epoch: 100 * e.success_rate for e in evals}
                                   for evals in group.evaluations]).sort_index(axis=1)
            mean, std = curves.mean(), curves.std(ddof=0).fillna(0)
            label = method_key(policy, budget, note).label()
            ax.plot(mean.index, mean.values, ms=4, mfc="none", label=label, **styles[label])
            ax.fill_between(mean.index, mean - std, mean + std, color=styles[label]["color"], alpha=0.2)
            highest = max(highest, float((mean + std).max()))
            if with_vision:
                vision.draw_reliance(panels[index * per_task + 1], group, styles[label], label)
        ax.set_title(task)
        ax.set_xlabel("epoch")
        ax.set_ylabel("success (%)")
        ax.grid(alpha=0.3)
        if with_vision:
            reliance = panels[index * per_task + 1]
            reliance.set_title(f"{task}: vision reliance")
            reliance.set_xlabel("training step")
            reliance.set_ylabel("(shuffled - true) / true loss")
            reliance.axhline(0, color="black", lw=0.8)
            reliance.grid(alpha=0.3)
    top = success_axis_top(highest)
    for index in range(len(tasks)):
        panels[index * per_task].set_ylim(-0.03 * top, 1.03 * top)
    # One legend for the figure, below the panels, in the tables' method order.
    handles = {h.get_label(): h for ax in panels for h in ax.get_lines() if not h.get_label().startswith("_")}
    labels = [m.label() for m in methods if m.label() in handles]
    fig.legend([handles[label] for label in labels], labels,
               loc="lower center", ncol=min(4, len(methods)), fontsize=8, frameon=False)
    title = "evaluation success during training" + (" and vision reliance" if with_vision else "")
    fig.suptitle(f"{suite}: {title} (mean ± std over seeds)", fontsize=10)
    fit_below_title(fig, legend_inches=0.2 + 0.14 * ((len(methods) - 1) // 4))
    path = out / f"learning_curves_{suite}.png"
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=120, bbox_inches="tight"))  # the legend below stays inside
    plt.close(fig)
    return path
