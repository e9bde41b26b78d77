"""The paper's reference numbers (results/paper/*.csv, transcribed from the LaTeX source)."""

from __future__ import annotations

import pandas as pd

from harness.errors import HarnessError
from harness.provenance import REPO_ROOT

PAPER_DIR = REPO_ROOT / "results" / "paper"


def load(table: str) -> pd.DataFrame:
    path = PAPER_DIR / f"{table}.csv"
    if not path.exists():
        raise HarnessError(f"paper table {path} is missing; it ships with the repository under results/paper/")
    return pd.read_csv(path)


def benchmarks() -> list[str]:
    """The paper's benchmarks, as its per-task table names them (a suite's YAML `benchmark` is one)."""
    return list(dict.fromkeys(load("results_per_task").benchmark))
