"""What `harness run` ends with: a short table of just the runs it ran (method, success, the
untrained floor, vision reliance, time), and where the LaTeX tables and the learning curves are."""

from __future__ import annotations

from pathlib import Path

from harness.evaluate.metrics import top_k_phrase
from harness.report.markdown import to_markdown
from harness.runs import RunRecord


def ran_table(records: list[RunRecord]) -> str:
    """One Markdown row per finished run, in the order they were planned."""
    import pandas as pd

    from harness.report.load import run_note
    from harness.report.tables import method_key

    rows = []
    for record in records:
        identity, trained = record.identity, sum(e.epoch > 0 for e in record.evaluations)
        untrained = record.success_untrained
        phrase = top_k_phrase(record.top_k, trained)
        rows.append({
            "method": method_key(identity.policy, identity.budget, run_note(record)).label(),
            "task": identity.task, "seed": identity.seed,
            "success (%)": f"{100 * record.success_top_k:.1f} ({phrase}"
                           + (")" if trained <= record.top_k else f" of {trained} evaluations)"),
            "untrained (%)": "—" if untrained is None else f"{100 * untrained:.0f}",
            # Does it use its images? ~0: it acts from proprioception alone (harness.evaluate.vision).
            "vision reliance": "—" if record.vision_final is None else
            f"{record.vision_final.reliance:+.3f} ± {record.vision_final.reliance_std:.3f}",
            # The session that finished it: a run resumed after an interruption counts its last part only.
            "time (min, last session)": "—" if record.timings is None else
            f"{record.timings.seconds_this_session / 60:.1f}",
            # Its processes' CPU time: the cost that does not depend on what else shared the machine.
            "CPU (min, last session)": "—" if record.timings is None or record.timings.cpu_seconds_this_session is None
            else f"{record.timings.cpu_seconds_this_session / 60:.1f}",
        })
    return to_markdown(pd.DataFrame(rows))


def where_lines(report_dir: Path) -> list[str]:
    """Where the report's LaTeX and figures are, for the lines after the table."""
    curves = sorted(report_dir.glob("learning_curves_*.png"))
    lines = [f"tables: {report_dir / 'tables.tex'} (LaTeX, every paper table) and {report_dir / 'tables.md'}"]
    if curves:
        lines.append("learning curves: " + ", ".join(str(p) for p in curves))
    return lines
