"""`harness export`: the small records of finished runs are copied into a folder to commit, laid out
so the report reads them, without weights, and never over a file that differs."""

import json
import shutil
from pathlib import Path

from harness.cli import main
from harness.runs import RunDir, export_records, finished_records, plan_export

# Committed records of finished runs (each run.json, eval.jsonl, train.jsonl, vision.jsonl).
STUDY = Path(__file__).resolve().parent.parent / "results" / "study_x3" / "metaworld"
HAMMER_DP = STUDY / "hammer" / "dp" / "cpu_pmask_x3" / "seed_0"
HAMMER_BLIND = STUDY / "hammer" / "dp-blind" / "cpu_pmask_x3" / "seed_0"


def _store_with(runs: Path, *sources: Path) -> list[Path]:
    """A results store under `runs` holding copies of the committed runs, each beside the files a
    finished run also has and that must not travel (weights, a checkpoint, its lock, a video)."""
    placed = []
    for source in sources:
        run_dir = RunDir(runs / source.relative_to(STUDY.parent))
        shutil.copytree(source, run_dir.path)
        run_dir.weights.parent.mkdir()
        run_dir.weights.write_bytes(b"weights")
        run_dir.checkpoint.write_bytes(b"checkpoint")
        run_dir.eval_weights.write_bytes(b"weights")
        run_dir.lock.write_text("")
        run_dir.videos.mkdir()
        (run_dir.videos / "seed_0_success.mp4").write_bytes(b"video")
        (run_dir.path / "eval_20_hierarchical-off.json").write_text('{"success_rate": 0.4}\n')
        placed.append(run_dir.path)
    return placed


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_export_copies_the_records_and_the_report_reads_them(tmp_path, capsys):
    runs, into = tmp_path / "runs", tmp_path / "results" / "study"
    dp, blind = _store_with(runs, HAMMER_DP, HAMMER_BLIND)

    assert main(["export", "--runs", str(runs), "--into", str(into)]) == 0
    out = capsys.readouterr().out
    assert "2 of 2 finished runs copied" in out and out.count("copied 5 file(s)") == 2, out
    for source in (dp, blind):
        there = into / source.relative_to(runs)
        assert sorted(p.name for p in there.iterdir()) == [
            "eval.jsonl", "eval_20_hierarchical-off.json", "run.json", "train.jsonl", "vision.jsonl"]
        assert all((there / name).read_bytes() == (source / name).read_bytes() for name in _tree(there))
    assert not list(into.rglob("*.pt")) and not list(into.rglob("*.mp4")) and not list(into.rglob(".lock"))
    assert [r.identity for r, _ in finished_records(into)] == [r.identity for r, _ in finished_records(runs)]

    # Again: nothing to copy, nothing rewritten.
    before = {p: p.stat().st_mtime_ns for p in into.rglob("*") if p.is_file()}
    assert main(["export", "--runs", str(runs), "--into", str(into)]) == 0
    assert "0 of 2 finished runs copied" in capsys.readouterr().out
    assert {p: p.stat().st_mtime_ns for p in into.rglob("*") if p.is_file()} == before


def test_a_file_that_differs_stops_the_export_before_anything_is_copied(tmp_path, capsys):
    runs, into = tmp_path / "runs", tmp_path / "study"
    dp, blind = _store_with(runs, HAMMER_DP, HAMMER_BLIND)
    export_records(plan_export(runs, into))
    shutil.rmtree(into / blind.relative_to(runs))  # the blind run is new to `into` again
    edited = into / dp.relative_to(runs) / "eval.jsonl"
    edited.write_text(edited.read_text() + "\n")
    before = _tree(into)

    assert main(["export", "--runs", str(runs), "--into", str(into)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: 1 problem(s), nothing was copied; first: ") and f"{edited} differs" in err, err
    assert err.count("\n") == 1
    assert _tree(into) == before  # the blind run was not copied either


def test_unfinished_and_unreadable_runs_are_left_out_and_named(tmp_path, capsys):
    runs, into = tmp_path / "runs", tmp_path / "study"
    _, blind, broken = _store_with(runs, HAMMER_DP, HAMMER_BLIND, STUDY / "pick-place-wall" / "dp" / "cpu_pmask_x3"
                                   / "seed_0")
    record = json.loads((blind / "run.json").read_text())
    (blind / "run.json").write_text(json.dumps({**record, "status": "running"}))
    (broken / "run.json").write_text("{ not json")

    assert main(["export", "--runs", str(runs), "--into", str(into)]) == 0
    out = capsys.readouterr().out
    assert "left out (running): metaworld/hammer/dp-blind/cpu_pmask_x3/seed_0" in out, out
    assert "left out (unreadable): metaworld/pick-place-wall/dp/cpu_pmask_x3/seed_0" in out, out
    assert [r.identity.policy for r, _ in finished_records(into)] == ["dp"]
    assert not (into / blind.relative_to(runs)).exists() and not (into / broken.relative_to(runs)).exists()


def test_a_destination_that_cannot_take_a_run_stops_the_export_before_anything_is_copied(tmp_path, capsys):
    runs, into = tmp_path / "runs", tmp_path / "study"
    _, blind = _store_with(runs, HAMMER_DP, HAMMER_BLIND)
    in_the_way = into / blind.relative_to(runs)
    in_the_way.parent.mkdir(parents=True)
    in_the_way.write_text("")  # a file where the blind run's folder goes
    assert main(["export", "--runs", str(runs), "--into", str(into)]) == 2
    err = capsys.readouterr().err
    assert f"{in_the_way} is a file where a folder should be" in err and err.count("\n") == 1, err
    assert sorted(p.name for p in into.rglob("*") if p.is_file()) == ["seed_0"]  # hammer/dp not copied either

    in_the_way.unlink()
    dangling = blind / "eval_50.json"
    dangling.symlink_to(tmp_path / "gone.json")
    assert main(["export", "--runs", str(runs), "--into", str(into), "--dry-run"]) == 2
    assert f"{dangling} is not a regular file" in capsys.readouterr().err


def test_dry_run_writes_nothing(tmp_path, capsys):
    runs, into = tmp_path / "runs", tmp_path / "study"
    _store_with(runs, HAMMER_DP)
    assert main(["export", "--runs", str(runs), "--into", str(into), "--dry-run"]) == 0
    assert "would copy 5 file(s)" in capsys.readouterr().out
    assert not into.exists()


def test_bad_input_is_one_error_line_before_any_copy(tmp_path, capsys):
    runs = tmp_path / "runs"
    (dp,) = _store_with(runs, HAMMER_DP)
    # The same run twice under one --runs (two stores side by side).
    shutil.copytree(runs, tmp_path / "both" / "a")
    shutil.copytree(runs, tmp_path / "both" / "b")
    (tmp_path / "a_file").write_text("")
    cases = [
        (["--runs", str(tmp_path / "missing"), "--into", str(tmp_path / "x")], "is not a folder"),
        (["--runs", str(runs), "--into", str(runs / "exported")], "lie one inside the other"),
        (["--runs", str(runs), "--into", str(tmp_path)], "lie one inside the other"),
        (["--runs", str(tmp_path / "both"), "--into", str(tmp_path / "x")], "two finished runs of"),
        (["--runs", str(dp / "checkpoints"), "--into", str(tmp_path / "x")], "no finished run under"),
        (["--runs", str(runs), "--into", str(tmp_path / "a_file")], "is a file, not a folder"),
        (["--runs", str(runs), "--into", str(tmp_path / "a_file"), "--dry-run"], "is a file, not a folder"),
    ]
    for argv, message in cases:
        assert main(["export", *argv]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and message in err and err.count("\n") == 1, (argv, err)
    assert not (tmp_path / "x").exists() and not (runs / "exported").exists()
