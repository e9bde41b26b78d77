"""scripts/expert_curves.py: RL trainings of one task side by side, from a finished expert's record and a
resumable training's checkpoint; bad input is one error: line."""

import json
import subprocess
import sys

from harness import provenance

SCRIPT = provenance.REPO_ROOT / "scripts" / "expert_curves.py"


def _curve(*successes):
    return [{"steps": 100_000 * (i + 1), "success": s, "train_return": 10.0 * i} for i, s in enumerate(successes)]


def _run(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                          cwd=provenance.REPO_ROOT)


def test_a_finished_and_a_resumable_training_plot_side_by_side(tmp_path):
    finished, resumable = tmp_path / "ppo", tmp_path / "sac"
    finished.mkdir(), resumable.mkdir()
    # A record from before files were hashed (no "files") still plots: only its curve is read.
    (finished / "expert.json").write_text(json.dumps({"success_curve": _curve(0.0, 0.1), "train_seconds": 600.0,
                                                      "finished": True}))
    # Where a checkpoint exists its curve is the longer one: it wins over the expert.json beside it.
    (resumable / "expert.json").write_text(json.dumps({"success_curve": _curve(0.0), "train_seconds": 60.0,
                                                       "finished": False}))
    (resumable / "checkpoint.json").write_text(json.dumps({"state": {"curve": _curve(0.0, 0.02, 0.08),
                                                                     "seconds": 1200.0}}))
    out = tmp_path / "curves.png"
    done = _run("--out", str(out), f"PPO={finished}", f"SAC={resumable}")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout.splitlines()[0])
    assert summary == {"PPO": {"steps": 200_000, "minutes": 10.0, "best_success": 0.1},
                       "SAC": {"steps": 300_000, "minutes": 20.0, "best_success": 0.08}}
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_input_is_one_error_line(tmp_path):
    for args, message in ((["--out", str(tmp_path / "x.png"), "NOLABEL"], "each training is LABEL=FOLDER"),
                          (["--out", str(tmp_path / "x.pdf"), f"A={tmp_path}"], "--out should be a .png"),
                          (["--out", str(tmp_path / "x.png"), f"A={tmp_path}"], "holds no expert.json")):
        done = _run(*args)
        assert done.returncode == 2 and done.stderr.strip().splitlines() == [done.stderr.strip()], done.stderr
        assert done.stderr.startswith("error: ") and message in done.stderr
    # An unreadable or malformed record is one error line too, without the trainer's --restart advice.
    for text, message in (("{not json", "is unreadable"), ("[1, 2]", "has no success curve")):
        broken = tmp_path / "broken"
        broken.mkdir(exist_ok=True)
        (broken / "checkpoint.json").write_text(text)
        done = _run("--out", str(tmp_path / "x.png"), f"A={broken}")
        assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
        assert message in done.stderr and "--restart" not in done.stderr
    assert not (tmp_path / "x.png").exists()
