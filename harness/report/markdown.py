"""GitHub Markdown tables (pandas' own `to_markdown` needs the optional `tabulate`)."""

from __future__ import annotations

import pandas as pd


def to_markdown(df: pd.DataFrame, float_format: str = "{:.1f}") -> str:
    def cell(value) -> str:
        if isinstance(value, float):
            return "—" if pd.isna(value) else float_format.format(value)
        return str(value)

    lines = ["| " + " | ".join(map(str, df.columns)) + " |", "|" + "---|" * len(df.columns)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines) + "\n"
