"""`harness expert-success`: expert success per task, measured here, beside the paper's expert table."""

from __future__ import annotations

import time
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from harness.atomic import write_text_atomic
from harness.data.collect import expert_success
from harness.report.markdown import to_markdown
from harness.report.tables import expert_table
from harness.suites.base import Suite


def write_expert_table(suite: Suite, tasks: list[str], attempts: int, seed: int, out: Path) -> pd.DataFrame:
    """Measures every task and writes the measurements (CSV, read by `harness report`) and the table
    beside the paper's (Markdown, the same join the report's expert table makes)."""
    rows = []
    for task in tqdm(tasks, desc="expert success", unit="task"):
        started = time.perf_counter()
        stats = expert_success(suite, task, attempts, seed)
        rows.append({"group": suite.group_of(task), "task": task, "expert": stats.expert, "attempts": stats.attempts,
                     "ours_%": 100 * stats.success_rate, "seconds": time.perf_counter() - started})
    table = pd.DataFrame(rows)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"expert_success_{suite.name}"
    write_text_atomic(out / f"{stem}.csv", table.to_csv(index=False, float_format="%.1f"))
    cells, _ = expert_table({suite.name: table})
    markdown = to_markdown(cells.rename_axis("task").reset_index())
    header = (f"Expert success on {suite.name}: {attempts} attempts per task, demo seeds of --seed {seed}; "
              f"paper: 200 episodes; {table['seconds'].sum():.0f} s in all.\n\n")
    write_text_atomic(out / f"{stem}.md", header + markdown)
    print(markdown)
    print(f"wrote {out / stem}.csv and .md")
    return table
