"""Expert success per task, measured here, beside the paper's expert table."""

from __future__ import annotations

import time
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from harness import paper
from harness.collect import expert_success
from harness.results_store import write_text_atomic
from harness.suites.base import Suite


def write_expert_table(suite: Suite, tasks: list[str], attempts: int, seed: int, out: Path) -> pd.DataFrame:
    reference = paper.load("expert_success")
    reference = reference[reference.benchmark == paper.BENCHMARK_OF_SUITE.get(suite.name, suite.name)]
    paper_rate = dict(zip(reference.task, reference.success_rate, strict=True))
    rows = []
    for task in tqdm(tasks, desc="expert success", unit="task"):
        started = time.perf_counter()
        stats = expert_success(suite, task, attempts, seed)
        rows.append({"group": suite.group_of(task), "task": task, "attempts": stats.attempts,
                     "ours_%": 100 * stats.success_rate, "paper_%": paper_rate.get(task, float("nan")),
                     "seconds": time.perf_counter() - started})
    table = pd.DataFrame(rows)
    table["diff"] = table["ours_%"] - table["paper_%"]
    out.mkdir(parents=True, exist_ok=True)
    stem = f"expert_success_{suite.name}"
    write_text_atomic(out / f"{stem}.csv", table.to_csv(index=False, float_format="%.1f"))
    header = (f"Expert success on {suite.name}: {attempts} attempts per task, demo seeds of --seed {seed}; "
              f"paper: 200 episodes.\n\n")
    mean_row = pd.DataFrame([{"group": "mean", "task": "", "attempts": attempts,
                              "ours_%": table["ours_%"].mean(), "paper_%": table["paper_%"].mean(),
                              "seconds": table["seconds"].sum(), "diff": table["diff"].mean()}])
    write_text_atomic(out / f"{stem}.md", header + paper.to_markdown(pd.concat([table, mean_row])))
    print(paper.to_markdown(table))
    print(f"wrote {out / stem}.csv and .md")
    return table
