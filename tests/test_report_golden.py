"""The report's tables, byte for byte: a fixed set of committed run records (stamped as this
checkout's policy code, so no row depends on git history) gives exactly the committed golden files.
A refactoring of harness/report must leave them as they are; a deliberate change to a table
rewrites them with `python tests/test_report_golden.py` and shows up, line by line, in the diff."""

import sys
from pathlib import Path

from helpers import copy_run_as_current_code

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = ROOT / "tests" / "golden" / "report"
# Meta-World's: three methods and an ablation variant on one task, one method on a second; every
# table the report writes from them (figures aside: their pixels are matplotlib's business).
RUNS = [f"metaworld/button-press-topdown/{policy}/cpu/seed_{seed}" for policy in ("dp", "h3dp", "dp3",
                                                                                  "h3dp-no-layering")
        for seed in range(3)] + [f"metaworld/drawer-open/dp/cpu/seed_{seed}" for seed in range(3)]
TABLES = ["summary", "per_task", "ablation_components", "dp3_segmentation"]


def write_tables(out: Path, work: Path) -> list[Path]:
    """The report's text files (tables, their LaTeX, the long CSV, the cost table) from RUNS, under out."""
    from harness.report.write import write_report

    for run in RUNS:
        copy_run_as_current_code(ROOT / "results" / "runs" / run, work / "runs" / run)
    write_report(work / "runs", out, TABLES, compare_paper=True)
    return sorted(p for p in out.iterdir() if p.suffix in (".md", ".tex", ".csv"))


def test_the_tables_are_the_golden_files_byte_for_byte(tmp_path):
    written = write_tables(tmp_path / "out", tmp_path)
    assert [p.name for p in written] == sorted(p.name for p in GOLDEN.iterdir()), "tables written"
    for path in written:
        assert path.read_bytes() == (GOLDEN / path.name).read_bytes(), f"{path.name} differs from tests/golden"


if __name__ == "__main__":  # rewrite the golden files after a deliberate change to a table
    import shutil
    import tempfile

    sys.path.insert(0, str(ROOT))
    with tempfile.TemporaryDirectory() as tmp:
        shutil.rmtree(GOLDEN, ignore_errors=True)
        GOLDEN.mkdir(parents=True)
        for path in write_tables(Path(tmp) / "out", Path(tmp)):
            shutil.copy(path, GOLDEN / path.name)
    print(f"wrote {GOLDEN}")
