"""How a table is written: booktabs LaTeX (the best cell bold), Markdown, the console's view, and
the tables.tex / tables.md that gather every table written."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from harness import registry
from harness.atomic import write_text_atomic
from harness.errors import HarnessError
from harness.report.markdown import to_markdown
from harness.report.tables import row_label, row_source, with_paper_delta


def _row_keys(index: pd.Index) -> tuple[list, list]:
    """Each row's group (a task, in a table with a row per (task, method); None otherwise) and its
    own key (a RowKey, or a task or setting name)."""
    if isinstance(index, pd.MultiIndex):
        if index.nlevels != 2:
            raise ValueError(f"a table's rows are a key or (group, key) pairs, not {index.nlevels} levels")
        return list(index.get_level_values(0)), list(index.get_level_values(1))
    return [None] * len(index), list(index)


def _labelled_index(index: pd.Index) -> pd.Index:
    groups, keys = _row_keys(index)
    labels = [row_label(key) for key in keys]
    if isinstance(index, pd.MultiIndex):
        return pd.MultiIndex.from_arrays([groups, labels], names=[index.names[0], index.names[1] or "method"])
    return pd.Index(labels, name="method")


def styled_latex(cells: pd.DataFrame, means: pd.DataFrame, caption: str, label: str) -> str:
    """booktabs LaTeX; the best mean of each column is bold, separately among ours and the paper's
    (and, in a table with a row per (task, method), within each task), where two or more rows of the
    block have a number (a row alone is not "best")."""
    groups, keys = _row_keys(cells.index)
    blocks = [(row_source(key), group) for group, key in zip(groups, keys, strict=True)]
    means = means.reindex(index=cells.index, columns=cells.columns).to_numpy(dtype=float)
    cells = cells.set_axis(_labelled_index(cells.index), axis=0)
    cells = cells.rename_axis(index=[None] * cells.index.nlevels)

    def bold_best(_: pd.DataFrame) -> pd.DataFrame:
        css = np.full(cells.shape, "", dtype=object)
        for block in dict.fromkeys(blocks):
            rows = [i for i, of in enumerate(blocks) if of == block]
            for column in range(cells.shape[1]):
                values = means[rows, column]
                if (~np.isnan(values)).sum() >= 2:
                    best = np.nanmax(values)
                    for row, value in zip(rows, values, strict=True):
                        if value == best:
                            css[row, column] = "font-weight: bold;"
        return pd.DataFrame(css, index=cells.index, columns=cells.columns)

    styler = cells.style.apply(bold_best, axis=None).format(escape="latex")
    styler = styler.format_index(escape="latex", axis=0).format_index(escape="latex", axis=1)
    grouped = cells.index.nlevels > 1
    latex = styler.to_latex(hrules=True, convert_css=True, caption=caption, label=label, position="ht",
                            column_format="l" * cells.index.nlevels + "c" * len(cells.columns),
                            sparse_index=False)  # the task on every row: no multirow package needed
    # Wide tables shrink to the line width instead of running off the page; a row per (task, method)
    # spends two columns on long labels.
    if len(cells.columns) > (3 if grouped else 6):
        latex = latex.replace("\\begin{tabular}", "\\resizebox{\\linewidth}{!}{\\begin{tabular}").replace(
            "\\end{tabular}", "\\end{tabular}}")
    return latex.replace("±", r"$\pm$").replace("—", "---").replace("Δ", r"$\Delta$").replace("†", r"\dag{}")


def labelled(table: pd.DataFrame) -> pd.DataFrame:
    """The table with its rows' labels as a `method` column (Markdown, CSV, console); a table with a
    row per (task, method) has its task as the column before."""
    return table.set_axis(_labelled_index(table.index), axis=0).reset_index()


def console_view(cells: pd.DataFrame, means: pd.DataFrame) -> pd.DataFrame:
    """A table as the console shows it: only the columns some row of ours fills, and the rows with
    a number in them (the LaTeX and Markdown files keep the paper's shape)."""
    means = means.reindex(index=cells.index, columns=cells.columns)
    ours = [row_source(row) == "ours" for row in cells.index]
    columns = [c for c in cells.columns if means.loc[ours, c].notna().any()]
    rows = means[columns].notna().any(axis=1) if columns else pd.Series(False, index=cells.index)
    return cells.loc[rows, columns]


def plain_caption(caption: str) -> str:
    """A LaTeX caption as Markdown text."""
    caption = caption.replace("$\\pm$", "±").replace("---", "—").replace("\\dag", "†")
    for char in "&%$#_{}":
        caption = caption.replace("\\" + char, char)
    return caption.replace("\\textasciitilde{}", "~").replace("\\textasciicircum{}", "^")


class TableWriter:
    """Writes each table as LaTeX + Markdown and remembers them for tables.tex / tables.md."""

    def __init__(self, out: Path, compare_paper: bool):
        self.out, self.compare_paper, self.written = out, compare_paper, []

    def table(self, name: str, cells: pd.DataFrame, means: pd.DataFrame, caption: str, paper_delta: bool = True):
        if self.compare_paper and paper_delta:
            cells = with_paper_delta(cells, means)
        markdown = to_markdown(labelled(cells))
        write_text_atomic(self.out / f"{name}.tex", styled_latex(cells, means, caption, f"tab:{name}"))
        write_text_atomic(self.out / f"{name}.md", markdown)
        self.written.append((name, caption, markdown))

    def finish(self) -> None:
        inputs = "\n".join(f"\\input{{{name}.tex}}" for name, _, _ in self.written)
        document = ("\\documentclass{article}\n\\usepackage[landscape,margin=1.5cm]{geometry}\n"
                    "\\usepackage{booktabs}\n\\usepackage{graphicx}\n\\begin{document}\n"
                    f"{inputs}\n\\end{{document}}\n")
        write_text_atomic(self.out / "tables.tex", document)
        markdown = "\n".join(f"## {name}\n\n{plain_caption(caption)}\n\n{table}"
                             for name, caption, table in self.written)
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
    return "".join(f" Not run here: {latex_text(', '.join(tasks))} ({latex_text(why)})."
                   for why, tasks in reasons.items())


def latex_text(text: str) -> str:
    """Plain text (a reason, a path; no backslashes) made safe inside a LaTeX caption."""
    for char in "&%$#_{}":
        text = text.replace(char, "\\" + char)
    return text.replace("~", "\\textasciitilde{}").replace("^", "\\textasciicircum{}")
