"""`harness run --suite smoke` end to end on the real simulator: demos, training, evaluation,
results store, report; a re-run skips; a corrupt dataset fails clearly and loses nothing."""

import json
import math
import shutil

import pytest

from harness.cli import main

# End to end: a module fixture runs `harness run` (three policies), then SIGTERM and worker CPU runs.
pytestmark = [pytest.mark.sim, pytest.mark.slow]


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("smoke")
    rc = main(["run", "--suite", "smoke", "--budget", "smoke", "--policies", "dp,dp_depth,dp-blind",
               "--out", str(root / "runs"), "--data", str(root / "data"), "--quiet"])
    return rc, root


def test_runs_record_vision_reliance_and_layouts(smoke_run):
    """Every run probes vision reliance on held-out demos (epochs 0, 5 and 10 at the smoke budget),
    the blind control's is exactly 0, and the evaluation layouts sit beside the demos' mean."""
    from harness.runs import read_record

    rc, root = smoke_run
    assert rc == 0
    records = {policy: read_record(root / "runs" / "smoke" / "button-press-topdown" / policy / "smoke" / "seed_0"
                                   / "run.json") for policy in ("dp", "dp_depth", "dp-blind")}
    for policy, record in records.items():
        assert [probe.epoch for probe in record.vision] == [0, 5, 10], policy
        held_out, training = record.vision_dataset, record.dataset
        assert held_out.content_hash != training.content_hash and "seed9999" in held_out.path
        layouts = record.layouts
        assert [layout.seed for layout in layouts.evaluation] == [1_000_000_000, 1_000_000_001]
        assert len(layouts.demo_mean) == 3 and all(len(lay.object_position) == 3 for lay in layouts.evaluation)
    assert all(probe.reliance == 0.0 and probe.feature_std is None for probe in records["dp-blind"].vision)
    assert all(probe.feature_std > 0 for probe in records["dp"].vision)
    report = root / "runs" / "report"
    table = (report / "vision_smoke.md").read_text()
    assert "| button-press-topdown | DP (blind: proprioception only) [ours, smoke] | +0.000 (n=1) |" in table
    assert (report / "success_by_layout_smoke.png").exists()


def test_reliance_by_input_gives_back_the_runs_probe_and_is_a_record_file(smoke_run, capsys):
    """`harness analyze reliance` shuffles each input alone on the run's own held-out windows: its
    all-visual row is training's last probe to the digit (and where it is not, nothing is written),
    the blind control's one row is its proprioception, `harness export` carries the file and the
    report tables it. (At this budget the policies read nothing yet, proprioception included: no row
    is asserted above 0.)"""
    from harness.runs import RunDir, read_record

    _, root = smoke_run
    base = root / "runs" / "smoke" / "button-press-topdown"
    run, blind = base / "dp_depth" / "smoke" / "seed_0", base / "dp-blind" / "smoke" / "seed_0"
    record_bytes = (run / "run.json").read_bytes()
    try:
        # a record whose last probe the weights do not give back: refused, nothing written
        tampered = json.loads(record_bytes)
        tampered["vision"][-1]["reliance"] += 1.0
        (run / "run.json").write_text(json.dumps(tampered))
        assert main(["analyze", "reliance", "--run", str(run)]) == 2
        assert "not the same measure, so nothing is written" in capsys.readouterr().err
        assert not (run / "reliance_by_input.json").exists()
        (run / "run.json").write_bytes(record_bytes)

        assert main(["analyze", "reliance", "--run", str(run)]) == 0  # on the device it trained on
        assert "as training's last probe" in capsys.readouterr().out
        written = json.loads((run / "reliance_by_input.json").read_text())
        rows = {tuple(row["keys"]): row for row in written["rows"]}
        assert list(rows) == [("rgb",), ("depth",), ("proprio",), ("rgb", "depth")]
        final = read_record(run / "run.json").vision_final
        assert rows[("rgb", "depth")]["reliance"] == pytest.approx(final.reliance, abs=1e-6)
        assert written["recorded_reliance"] == final.reliance and written["windows"] == final.windows
        assert written["device"] == "cpu" and all(math.isfinite(row["reliance"]) for row in rows.values())
        assert main(["export", "--runs", str(root / "runs"), "--into", str(root / "exported")]) == 0
        exported = root / "exported" / "smoke" / "button-press-topdown" / "dp_depth" / "smoke" / "seed_0"
        assert (exported / "reliance_by_input.json").read_bytes() == (run / "reliance_by_input.json").read_bytes()
        assert main(["analyze", "reliance", "--run", str(blind), "--device", "cpu"]) == 0
        blind_rows = json.loads((blind / "reliance_by_input.json").read_text())["rows"]
        assert [row["keys"] for row in blind_rows] == [["proprio"]] and math.isfinite(blind_rows[0]["reliance"])
        # the report's table of it: a row per task and method, a column per input, the analysed runs only
        out = root / "inputs_report"
        assert main(["report", "--runs", str(root / "runs"), "--out", str(out), "--table", "per_task"]) == 0
        table = (out / "vision_inputs_smoke.md").read_text()
        assert table.splitlines()[0] == "| task | method | rgb | depth | proprio |"
        assert "| button-press-topdown | DP (w/ depth) [ours, smoke] |" in table
        assert "| DP [ours, smoke] |" not in table  # not analysed
    finally:  # the module's other tests see the runs as `harness run` left them
        (run / "run.json").write_bytes(record_bytes)
        for analysed in (run, blind):
            RunDir(analysed).reliance_by_input.unlink(missing_ok=True)
        shutil.rmtree(root / "exported", ignore_errors=True)


def test_offline_fit_of_finished_runs(smoke_run, capsys, monkeypatch):
    """`harness analyze fit`: executed-action errors on the run's held-out and training windows. A
    policy that returned the demonstrator's own chunks would err 0, and it is asked in eval mode;
    shuffling an RGB-D policy's images moves its actions; the same at the same seed; the mean action's
    error is what it is by hand; no shuffled column for the blind control; a store that is not the
    record's is refused and nothing is written; the file is a record file that `harness export`
    carries and the report tables."""
    import numpy as np

    from harness.evaluate.vision import HeldOutWindows
    from harness.report import offline_fit
    from harness.runs import RunDir, load_finished

    _, root = smoke_run
    base = root / "runs" / "smoke" / "button-press-topdown"
    run, blind = base / "dp_depth" / "smoke" / "seed_0", base / "dp-blind" / "smoke" / "seed_0"

    def finished_windows(path):  # the probe's held-out windows (the training ones are as many)
        return RunDir(path).record().vision_final.windows

    record_bytes = (run / "run.json").read_bytes()
    try:
        # a record whose held-out store is not the one on disk: refused, nothing written
        tampered = json.loads(record_bytes)
        tampered["vision_dataset"]["content_hash"] = "0" * 64
        (run / "run.json").write_text(json.dumps(tampered))
        assert main(["analyze", "fit", "--run", str(run)]) == 2
        assert "is not the held-out demo store of its vision probe" in capsys.readouterr().err
        assert not (run / "offline_fit.json").exists()
        (run / "run.json").write_bytes(record_bytes)

        assert main(["analyze", "fit", "--run", str(run)]) == 0  # on the device it trained on
        fit = RunDir(run).action_fit()
        assert fit.of_record(RunDir(run).record()) and fit.device == "cpu" and fit.seed == 0
        assert fit.windows == fit.held_out_windows == finished_windows(run)
        assert fit == offline_fit.analyze_fit(run, seed=0)
        assert all(np.isfinite(v) and v > 0 for v in (fit.held_out_policy, fit.held_out_shuffled, fit.training_policy))
        assert fit.held_out_shuffled != fit.held_out_policy
        finished = load_finished(run)
        horizons = finished.config.horizons
        training = HeldOutWindows.from_dataset(finished.dataset, horizons, finished.policy.obs_keys,
                                               finished.config.vision_probe).batch["action"]
        executed = training[:, horizons.obs_horizon - 1:horizons.obs_horizon - 1 + horizons.action_horizon]
        by_hand = (executed - executed.reshape(-1, executed.shape[-1]).mean(0)).abs().mean()
        assert fit.training_mean_action == pytest.approx(float(by_hand), rel=1e-6)
        assert main(["analyze", "fit", "--run", str(blind), "--seed", "3"]) == 0
        assert RunDir(blind).action_fit().held_out_shuffled is None

        # The policy is asked in eval mode (p-masking and crops off); an oracle that answers every window
        # with the demonstrator's own chunk errs 0 in every column but the mean action's.
        modes = []
        original = type(finished.policy).predict_action

        def watched(self, obs):
            modes.append(self.training)
            return original(self, obs)

        with monkeypatch.context() as patch:
            patch.setattr(type(finished.policy), "predict_action", watched)
            offline_fit.analyze_fit(run, seed=0)
            patch.setattr(offline_fit, "predicted", lambda policy, batch, *args: batch["action"])
            perfect = offline_fit.analyze_fit(run, seed=0)
        assert modes and not any(modes)
        assert perfect.training_policy == perfect.held_out_policy == perfect.held_out_shuffled == 0.0
        assert perfect.training_mean_action == fit.training_mean_action > 0

        assert main(["analyze", "fit", "--run", str(run)]) == 0
        # An --option over the run's own goes to its own file, which says so; one that acts only in
        # training (p-masking) leaves eval-mode actions as they were; another policy's option is refused.
        assert main(["analyze", "fit", "--run", str(run), "--option", "dp_depth.proprio_mask=true"]) == 0
        masked = json.loads((run / "offline_fit_proprio_mask-true.json").read_text())
        assert masked["policy_options"] == {"proprio_mask": True} and RunDir(run).action_fit().policy_options == {}
        assert masked["training_policy"] == fit.training_policy and masked["held_out_policy"] == fit.held_out_policy
        assert main(["analyze", "fit", "--run", str(run), "--option", "h3dp.hierarchical_action=false"]) == 2
        assert capsys.readouterr().err.startswith("error:")
        assert main(["export", "--runs", str(root / "runs"), "--into", str(root / "exported")]) == 0
        exported = root / "exported" / "smoke" / "button-press-topdown" / "dp_depth" / "smoke" / "seed_0"
        for name in ("offline_fit.json", "offline_fit_proprio_mask-true.json"):
            assert (exported / name).read_bytes() == (run / name).read_bytes()
        out = root / "fit_report"
        assert main(["report", "--runs", str(root / "runs"), "--out", str(out), "--table", "per_task"]) == 0
        table = (out / "offline_fit_smoke.md").read_text()
        assert f"{fit.training_policy:.3f} (n=1)" in table and "| DP [ours, smoke] |" not in table  # not analysed
        assert main(["analyze", "fit", "--run", str(root / "runs"), "--seed", "-1"]) == 2
        assert capsys.readouterr().err.startswith("error:")
    finally:  # the module's other tests see the runs as `harness run` left them
        (run / "run.json").write_bytes(record_bytes)
        for analysed in (run, blind):
            for file in analysed.glob("offline_fit*.json"):
                file.unlink()
        shutil.rmtree(root / "exported", ignore_errors=True)


def test_run_writes_complete_records(smoke_run):
    rc, root = smoke_run
    assert rc == 0
    for policy in ("dp", "dp_depth"):
        run = root / "runs" / "smoke" / "button-press-topdown" / policy / "smoke" / "seed_0"
        record = json.loads((run / "run.json").read_text())
        assert record["status"] == "complete"
        for key in ("code_sha", "packages", "dataset", "seed", "budget", "config", "config_hash", "timings",
                    "simulator_versions"):
            assert key in record, key
        assert len(record["dataset"]["content_hash"]) == 64
        assert record["packages"]["torch"].startswith("2.13")
        assert [e["epoch"] for e in record["evaluations"]] == list(range(11))
        evals = [json.loads(line) for line in (run / "eval.jsonl").read_text().splitlines()]
        seeds = [e["seed"] for e in evals[0]["episodes"]]
        assert seeds == [1_000_000_000, 1_000_000_001]  # evaluation seed range, same at every evaluation
        assert all([e["seed"] for e in row["episodes"]] == seeds for row in evals)
        assert list((run / "videos").glob("*.mp4"))
        assert (run / "checkpoints" / "policy.pt").exists()
    report = root / "runs" / "report"
    for name in ("results_long.csv", "per_task_smoke.tex", "per_task_smoke.md", "summary.tex",
                 "learning_curves_smoke.png"):
        assert (report / name).exists(), name
    tex = (report / "per_task_smoke.tex").read_text()
    assert r"\toprule" in tex and r"\bfseries" in tex and "top-k" in tex
    long = (report / "results_long.csv").read_text().splitlines()
    assert long[0].startswith("suite,group,task,policy,budget,note,method,source,success_mean,success_std,n_seeds")


def test_rerun_skips_completed_runs(smoke_run, capsys):
    _, root = smoke_run
    record_path = root / "runs" / "smoke" / "button-press-topdown" / "dp" / "smoke" / "seed_0" / "run.json"
    before = record_path.read_text()
    assert main(["run", "--suite", "smoke", "--budget", "smoke", "--policies", "dp", "--out", str(root / "runs"),
                 "--data", str(root / "data"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "skip" in out
    assert record_path.read_text() == before
    # It ends with what ran: the run's row (method, task, seed, success, floor, time) and the files.
    what_ran = out.split("what ran", 1)[1]
    assert ("| method | task | seed | success (%) | untrained (%) | vision reliance | time (min, last session) "
            "| CPU (min, last session) |") in what_ran
    assert "| DP [ours, smoke] | button-press-topdown | 0 |" in what_ran
    assert f"tables: {root / 'runs' / 'report' / 'tables.tex'}" in what_ran
    assert "learning curves: " in what_ran


def test_without_flags_run_compares_the_suites_methods_at_its_budget(capsys):
    """`harness run --suite smoke` is the first command: H3DP vs DP beside the blind control at the
    `quick` budget; every other suite runs the paper's Table 1 methods and the blind control at the
    `cpu` budget. Both say so first."""
    assert main(["run", "--suite", "smoke", "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "policies: h3dp,dp,dp-blind (default: the suite's comparison; --policies to choose)"
    assert lines[1].startswith("budget: quick (default")
    assert main(["run", "--suite", "metaworld", "--tasks", "reach", "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == ("policies: h3dp,dp,dp_depth,dp3,dp-blind (default: the paper's Table 1 methods and "
                        "the blind control; --policies to choose)")
    assert lines[1].startswith("budget: cpu (default")


def test_corrupt_dataset_is_a_clear_error_and_nothing_is_lost(smoke_run, tmp_path, capsys):
    _, root = smoke_run
    data = tmp_path / "data"
    shutil.copytree(root / "data", data)
    dataset = next(data.rglob("*_seed0_*.zarr"))  # the training demos (seed9999: the held-out ones)
    shutil.rmtree(dataset / "meta" / "episode_ends")
    files_before = sorted(p.relative_to(data) for p in data.rglob("*"))
    rc = main(["train", "--suite", "smoke", "--task", "button-press-topdown", "--policy", "dp", "--budget", "smoke",
               "--out", str(tmp_path / "runs"), "--data", str(data), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "corrupt" in err[0] and str(dataset) in err[0]
    assert sorted(p.relative_to(data) for p in data.rglob("*")) == files_before


def test_demos_that_cannot_be_had_fail_each_run_without_a_second_try(smoke_run, tmp_path, capsys):
    """`harness run` tries a dataset once: its training jobs fail on that error, naming it, instead of
    collecting (or reading) it again each."""
    _, root = smoke_run
    data = tmp_path / "data"
    shutil.copytree(root / "data", data)
    dataset = next(data.rglob("*_seed0_*.zarr"))  # the training demos (seed9999: the held-out ones)
    shutil.rmtree(dataset / "meta" / "episode_ends")
    rc = main(["run", "--suite", "smoke", "--budget", "smoke", "--policies", "dp,dp_depth", "--out",
               str(tmp_path / "runs"), "--data", str(data), "--quiet"])
    captured = capsys.readouterr()
    # One error line for the dataset, as it was tried; then the command's own.
    assert rc == 2 and captured.err.count("corrupt") == 2 and captured.err.startswith(f"error: dataset {dataset}")
    assert "grid: 0 of 2 jobs finished, 2 failed" in captured.out
    runs = tmp_path / "runs" / "smoke" / "button-press-topdown"
    for policy in ("dp", "dp_depth"):  # no record to point at: the line says why
        assert f"  failed: {runs / policy / 'smoke' / 'seed_0'}: no demos (dataset {dataset} is corrupt" in captured.out
    assert not (tmp_path / "runs" / "smoke" / "button-press-topdown").exists()


def test_unknown_policy_and_budget_fail_before_any_work(tmp_path, capsys):
    assert main(["run", "--suite", "smoke", "--policies", "nope", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown policy 'nope'" in err[0]
    assert main(["run", "--suite", "smoke", "--budget", "huge", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown budget 'huge'" in err[0]
    assert not (tmp_path / "r").exists()


def test_carp_and_dp_dinov2_train_and_evaluate_through_harness_run(smoke_run, tmp_path, monkeypatch, capsys):
    _, root = smoke_run
    monkeypatch.delenv("H3DP_DINOV2_WEIGHTS", raising=False)
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    out, data = tmp_path / "runs", str(root / "data")
    # No pretrained weights here and no explicit choice: one clear error line, exit code 2.
    assert main(["run", "--suite", "smoke", "--budget", "smoke", "--policies", "dp_dinov2", "--out", str(out),
                 "--data", data, "--quiet"]) == 2
    assert "weights=random" in capsys.readouterr().err
    # One 14-px patch a frame: ViT-S's training cost grows with its tokens (3 x 3 patches at smoke's 42 px made
    # this test 2.5 min); other sizes are tested in test_dp_dinov2.py.
    assert main(["run", "--suite", "smoke", "--budget", "smoke", "--policies", "carp,dp_dinov2",
                 "--option", "dp_dinov2.weights=random", "--option", "dp_dinov2.input_size=14",
                 "--out", str(out), "--data", data, "--quiet"]) == 0
    runs = out / "smoke" / "button-press-topdown"
    carp = json.loads((runs / "carp" / "smoke" / "seed_0" / "run.json").read_text())
    dino = json.loads((runs / "dp_dinov2" / "smoke" / "seed_0" / "run.json").read_text())
    assert carp["status"] == dino["status"] == "complete"
    assert [e["epoch"] for e in carp["evaluations"]] == [0, *range(3, 13)]  # none in the tokenizer phase (1-2)
    phases = [json.loads(line)["phase"] for line in (runs / "carp" / "smoke" / "seed_0" / "train.jsonl").open()]
    assert phases == ["tokenizer"] * 2 + ["policy"] * 10
    assert dino["policy_provenance"]["encoder_weights"] == "random"
    assert dino["config"]["policy_options"]["weights"] == "random"
    assert dino["config"]["policy_options"]["input_size"] == 14
    table = (out / "report" / "per_task_smoke.md").read_text()
    assert "DP-DINOv2 (random init, input_size=14) [ours, smoke]" in table and "CARP [ours, smoke]" in table


def test_report_writes_every_table_and_the_latex_compiles(smoke_run, tmp_path):
    import shutil
    import subprocess

    from harness.report.comparisons import TABLE_NAMES

    _, root = smoke_run
    out = tmp_path / "report"
    assert main(["report", "--runs", str(root / "runs"), "--out", str(out), "--all", "--compare-paper"]) == 0
    for name in TABLE_NAMES:
        if name == "inference_speed":
            continue  # needs `harness bench inference` (tested below)
        stem = "per_task_smoke" if name == "per_task" else name
        tex = (out / f"{stem}.tex").read_text()
        assert r"\toprule" in tex and r"\bottomrule" in tex, stem
        assert (out / f"{stem}.md").exists(), stem
    carp = (out / "carp.md").read_text()
    assert "CARP (paper)" in carp and "| — |" in carp and "Δ paper" in carp  # no CARP run here: dashes
    assert "DP [ours, smoke]" in carp
    assert r"\input{summary.tex}" in (out / "tables.tex").read_text()
    assert "| button-press-topdown | DP [ours, smoke] | 0 |" in (out / "runs_smoke.md").read_text()
    if shutil.which("pdflatex") is None or shutil.which("pdftoppm") is None:
        pytest.skip("pdflatex/pdftoppm not installed (scripts/setup.sh installs them)")
    compiled = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "tables.tex"], cwd=out,
                              capture_output=True, text=True, timeout=120)
    assert compiled.returncode == 0, compiled.stdout[-2000:]
    subprocess.run(["pdftoppm", "-png", "-r", "50", "-f", "1", "-l", "1", "tables.pdf", "page"], cwd=out,
                   check=True, timeout=60)
    page = next(out.glob("page*.png"))
    assert page.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and page.stat().st_size > 5000


def test_spectrum_of_a_trained_diffusion_run(smoke_run, tmp_path):
    import pandas as pd

    _, root = smoke_run
    run = root / "runs" / "smoke" / "button-press-topdown" / "dp" / "smoke" / "seed_0"
    assert main(["analyze", "spectrum", "--run", str(run), "--samples", "8", "--out", str(tmp_path)]) == 0
    table = pd.read_csv(tmp_path / "spectrum.csv")
    boundaries = list(dict.fromkeys(table.boundary))
    assert boundaries == ["tau_4", "tau_3", "tau_2", "tau_1", "tau_0"]
    assert sorted(table.frequency.unique()) == [0, 1, 2]  # rfft of T_p = 4 steps
    assert (table[table.boundary == "tau_4"].distance_left == 1.0).all()
    assert (table[table.boundary == "tau_0"].distance_left == 0.0).all()
    assert (tmp_path / "spectrum.png").stat().st_size > 10_000


def test_inference_bench_and_asynchronous_evaluation(smoke_run, tmp_path):
    import pandas as pd

    _, root = smoke_run
    bench = tmp_path / "runs" / "bench"
    assert main(["bench", "inference", "--suite", "smoke", "--policies", "dp", "--budget", "smoke", "--steps", "8",
                 "--out", str(bench), "--quiet"]) == 0
    table = pd.read_csv(bench / "inference_speed.csv")
    assert list(table["mode"]) == ["sync", "async", "async+te0.01"] and (table.fps > 0).all()
    assert main(["report", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "out"),
                 "--table", "inference_speed"]) == 0
    assert "async / sync" in (tmp_path / "out" / "inference_speed.md").read_text()

    run = root / "runs" / "smoke" / "button-press-topdown" / "dp" / "smoke" / "seed_0"
    assert main(["eval", "--run", str(run), "--episodes", "2", "--workers", "1", "--async",
                 "--temporal-ensemble"]) == 0
    result = json.loads((run / "eval_2_async+te0.01.json").read_text())
    assert result["execution"] == {"asynchronous": True, "temporal_ensemble": 0.01}
    assert [e["seed"] for e in result["episodes"]] == [1_000_000_000, 1_000_000_001]  # the same initial states


def test_eval_with_a_policy_option_names_it_and_bad_options_fail_before_evaluating(smoke_run, capsys, monkeypatch):
    """`harness eval --option` rebuilds the policy around the same weights (for an inference-only
    change such as H3DP's hierarchical_action; here one that acts only in training), in the evaluation
    workers too, names it in the file and records it; an option of another policy, an unknown key and
    one that changes the weights' shapes are each one error line, before any episode."""
    from harness.evaluate import evaluator

    configs = []

    class Recording(evaluator.Evaluator):  # the real evaluator, its config noted: what the workers build from
        def __init__(self, config, *args, **kwargs):
            configs.append(config)
            super().__init__(config, *args, **kwargs)

    monkeypatch.setattr(evaluator, "Evaluator", Recording)
    _, root = smoke_run
    run = root / "runs" / "smoke" / "button-press-topdown" / "dp" / "smoke" / "seed_0"
    assert main(["eval", "--run", str(run), "--episodes", "2", "--workers", "2",
                 "--option", "dp.proprio_dropout=0.5"]) == 0
    (config,) = configs
    assert config.policy_options["proprio_dropout"] == 0.5 and config.eval.workers == 2
    assert "proprio_dropout=0.5): success" in capsys.readouterr().out
    result = json.loads((run / "eval_2_proprio_dropout-0.5.json").read_text())
    assert result["policy_options"] == {"proprio_dropout": 0.5} and len(result["episodes"]) == 2
    before = sorted(p.name for p in run.iterdir())
    for option, message in [("dp_depth.use_depth=true", "which is not this run's policy (dp)"),
                            ("dp.no_such_key=1", "no_such_key"),
                            ("dp.down_dims=[8, 16]", "cannot be loaded")]:
        assert main(["eval", "--run", str(run), "--episodes", "2", "--option", option]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and message in err and err.count("\n") == 1, (option, err)
    assert sorted(p.name for p in run.iterdir()) == before


def test_a_runs_cpu_time_counts_its_evaluation_workers(smoke_run, tmp_path):
    """The record's CPU seconds are the run's own and its evaluation workers' (reaped when it ends):
    at least what the children reaped during the command used, at most the command's total."""
    import subprocess
    import sys

    import yaml

    _, root = smoke_run
    from harness.budgets import load_budget

    budget = {k: v for k, v in load_budget("smoke").items() if k != "_source"}
    budget["defaults"]["eval"]["workers"] = 2
    budget["defaults"]["train"]["epochs"] = 2  # 3 evaluations: the workers' CPU still dwarfs the training's
    (tmp_path / "two_workers.yaml").write_text(yaml.safe_dump(budget))
    # Measured in a fresh interpreter: in this one, a child left by an earlier test may be reaped inside
    # the window and counted as a worker of this run (it failed that way once).
    argv = ["run", "--suite", "smoke", "--policies", "dp", "--budget", str(tmp_path / "two_workers.yaml"),
            "--out", str(tmp_path / "runs"), "--data", str(root / "data"), "--quiet"]
    measure = ("import json, os, sys\n"
               "from harness.cli import main\n"
               "before = os.times()\n"
               "rc = main(sys.argv[1:])\n"
               "after = os.times()\n"
               "print(json.dumps({'rc': rc, 'children': after.children_user + after.children_system"
               " - before.children_user - before.children_system,"
               " 'own': after.user + after.system - before.user - before.system}))\n")
    finished = subprocess.run([sys.executable, "-c", measure, *argv], capture_output=True, text=True)
    assert finished.returncode == 0, finished.stderr[-4000:]  # the traceback the in-process call showed
    measured = json.loads(finished.stdout.strip().splitlines()[-1])
    assert measured["rc"] == 0
    children = measured["children"]
    total = children + measured["own"]
    run = tmp_path / "runs" / "smoke" / "button-press-topdown" / "dp" / "smoke" / "seed_0" / "run.json"
    timings = json.loads(run.read_text())["timings"]
    recorded = timings["cpu_seconds_this_session"]
    assert children > 0 and children <= recorded <= total
    # The work's cost, kept row by row in the histories (what a resumed run sums over its sessions): the evaluation
    # rows carry their workers' CPU, start-up included, and the work's CPU is never more than the session's; its
    # wall time is within the session's. What the reaped workers spent after their last report (mostly their exit:
    # 2.9 s for the two here, 17% of this tiny run's worker CPU, measured under load) is in the session's CPU but in
    # no row, so the rows hold most, not all, of it: without the workers' CPU they would hold only the caller's few
    # milliseconds per submission.
    evaluations = [json.loads(line) for line in (run.parent / "eval.jsonl").read_text().splitlines()]
    epochs = [json.loads(line) for line in (run.parent / "train.jsonl").read_text().splitlines()]
    probes = [json.loads(line) for line in (run.parent / "vision.jsonl").read_text().splitlines()]
    assert all(row["seconds"] > 0 and row["cpu_seconds"] > 0 for row in evaluations + epochs + probes)
    assert timings["work_cpu_seconds"] == pytest.approx(sum(r["cpu_seconds"] for r in evaluations + epochs + probes))
    assert 0.5 * children < sum(row["cpu_seconds"] for row in evaluations)
    assert timings["work_cpu_seconds"] <= recorded
    assert 0 < timings["work_seconds"] <= timings["seconds_this_session"]
    assert 0 < timings["work_wall_seconds"] <= timings["seconds_this_session"]


def test_sigterm_marks_the_run_interrupted_and_leaves_no_worker_processes(smoke_run, tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    import yaml

    _, root = smoke_run
    from harness.budgets import load_budget

    budget = {k: v for k, v in load_budget("smoke").items() if k != "_source"}
    budget["defaults"]["eval"]["workers"] = 2  # a process pool, whose workers must not outlive the run
    budget["defaults"]["train"]["epochs"] = 40
    (tmp_path / "two_workers.yaml").write_text(yaml.safe_dump(budget))
    command = [sys.executable, "-m", "harness.cli", "run", "--suite", "smoke", "--policies", "dp", "--budget",
               str(tmp_path / "two_workers.yaml"), "--out", str(tmp_path / "runs"), "--data", str(root / "data"),
               "--quiet"]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    record = tmp_path / "runs" / "smoke" / "button-press-topdown" / "dp" / "smoke" / "seed_0" / "eval.jsonl"
    deadline = time.time() + 240
    while not record.exists() and time.time() < deadline and process.poll() is None:
        time.sleep(0.5)  # the first evaluation has started the worker pool
    children = [int(p) for p in subprocess.run(["pgrep", "-P", str(process.pid)], capture_output=True,
                                               text=True).stdout.split()]
    assert children, "no evaluation workers were started"
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 143 and "terminated" in stderr
    run = json.loads((record.parent / "run.json").read_text())
    assert run["status"] == "interrupted" and run["error"] == "Terminated: stopped by SIGTERM"
    time.sleep(1)
    for pid in children:
        alive = os.path.exists(f"/proc/{pid}") and "Z" not in open(f"/proc/{pid}/stat").read().split()[2]
        assert not alive, f"worker {pid} outlived the run"
