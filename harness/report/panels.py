"""The layout the report's per-task figures share: a grid of panels, at most four to a row, with one
legend below and a title above."""
from __future__ import annotations

import math

PANELS_PER_ROW = 4


def task_grid(tasks: int, per_task: int, panel_size: tuple[float, float], min_width: float = 0.0):
    """A figure with `per_task` panels for each of `tasks` tasks, at most PANELS_PER_ROW panels a row,
    and its panels in reading order; the spare ones at the end are switched off."""
    import matplotlib.pyplot as plt

    cols = min(PANELS_PER_ROW // per_task, tasks)
    rows = math.ceil(tasks / cols)
    width, height = panel_size
    fig, axes = plt.subplots(rows, cols * per_task, figsize=(max(min_width, width * cols * per_task), height * rows),
                             squeeze=False)
    panels = list(axes.flat)
    for ax in panels[tasks * per_task:]:
        ax.axis("off")
    return fig, panels


def fit_below_title(fig, legend_inches: float, title_inches: float = 0.15) -> None:
    """Lay the panels out leaving room, in inches (so a tall figure wastes none), for the legend
    below them and the title above."""
    height = fig.get_figheight()
    fig.tight_layout(rect=(0, legend_inches / height, 1, 1 - title_inches / height))
