"""How a table is written: booktabs LaTeX (the best cell bold), Markdown, the console's view, and
the tables.tex / tables.md that gather every table written."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from harness import registry
from harness.atomic import write_text_atomic
from harness.errors import HarnessError
from harness.report.markdown import to_markdown
from harness.report.tables import row_label, row_source, with_paper_delta


def styled_latex(cells: pd.DataFrame, means: pd.DataFrame, caption: str, label: str) -> str:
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
