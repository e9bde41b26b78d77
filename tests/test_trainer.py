"""Trainer: resume after a crash from `latest`, never redoing a finished evaluation."""

import dataclasses
import json

import pytest
from helpers import policy_context_for_tests, require_torch_extra, write_random_store

torch = require_torch_extra()

from harness.budgets import WindowSpec, resolve  # noqa: E402
from harness.data.sampler import WindowSampler, compute_stats  # noqa: E402
from harness.policy_factory import build_policy  # noqa: E402
from harness.runs import EvalResult, RunDir, RunIdentity  # noqa: E402
from harness.train.trainer import Trainer  # noqa: E402


def eval_log(run_dir):
    return [json.loads(line) for line in run_dir.eval_log.read_text().splitlines()]


class Crash(Exception):
    pass


@pytest.fixture()
def setup(tmp_path):
    config = resolve("smoke", "metaworld", "dp")
    config = dataclasses.replace(config, train=dataclasses.replace(config.train, epochs=5, eval_every_epochs=2,
                                                                   checkpoint_every_epochs=1, batch_size=16))
    dataset = write_random_store(tmp_path / "d.zarr", config.image_size)
    context = policy_context_for_tests(config, (1.0, 2.2))

    def make_trainer(evaluate, on_epoch_end=None):
        torch.manual_seed(0)
        policy = build_policy(config, context)
        policy.fit_normalizer(compute_stats(dataset, ("action", "proprio")))
        sampler = WindowSampler(dataset, WindowSpec(2, 2, 4), policy.obs_keys)
        run_dir = RunDir.of(tmp_path / "runs", RunIdentity("s", "t", "dp", "smoke", 0))
        return Trainer(policy, sampler, config.train, run_dir, seed=0,
                       evaluate=evaluate, progress=False, on_epoch_end=on_epoch_end)

    return make_trainer, tmp_path


def test_resume_continues_from_latest_and_keeps_finished_evaluations(setup):
    make_trainer, tmp_path = setup
    calls = []

    def evaluate(policy, epoch):
        calls.append(epoch)
        return EvalResult(epoch / 10)

    def crash_after_three(epoch):
        if epoch == 3:
            raise Crash()

    with pytest.raises(Crash):
        make_trainer(evaluate, crash_after_three).fit()
    assert calls == [0, 2]
    run_dir = RunDir.of(tmp_path / "runs", RunIdentity("s", "t", "dp", "smoke", 0))
    assert [row["epoch"] for row in eval_log(run_dir)] == [0, 2]
    weights_at_crash = torch.load(run_dir.checkpoint, weights_only=False)["policy"]

    resumed = make_trainer(evaluate)
    assert resumed.load() and resumed.state.epoch == 3
    for key, value in resumed.policy.state_dict().items():
        torch.testing.assert_close(value, weights_at_crash[key])
    state = resumed.fit()
    assert calls == [0, 2, 4, 5]  # 0 and 2 were not redone; 5 is the final epoch
    assert [row.epoch for row in state.train_history] == [1, 2, 3, 4, 5]
    assert [row["epoch"] for row in eval_log(run_dir)] == [0, 2, 4, 5]
    assert state.step == 5 * resumed.steps_per_epoch


class Running:
    """An evaluation that runs beside training (`eval.overlap`) and ends once the trainer has trained
    `epochs_to_run` more epochs; its weights were snapshotted at submission."""

    def __init__(self, trainer: list, weights: dict, epochs_to_run: int):
        self.trainer = trainer  # [the Trainer], filled once it is built
        self.until = trainer[0].state.epoch + epochs_to_run
        self.value = float(next(iter(weights.values())).flatten()[0])  # what the evaluated weights were
        self.waited = False

    def done(self) -> bool:
        return self.trainer[0].state.epoch >= self.until

    def result(self) -> EvalResult:
        self.waited = self.waited or not self.done()
        return EvalResult(self.value)


def test_overlapping_evaluations_record_the_submitted_weights_in_epoch_order(setup):
    """Training goes on while an evaluation runs; each result is of the weights at its own epoch, the
    history stays in epoch order, and the trainer waits only where it must (a checkpoint after the
    evaluated epoch, the next evaluation, the end)."""
    make_trainer, tmp_path = setup
    trainer: list = []
    submitted: dict[int, Running] = {}
    snapshots: dict[int, float] = {}

    def evaluate(policy, epoch):
        weights = {k: v.clone() for k, v in policy.state_dict().items()}
        submitted[epoch] = Running(trainer, weights, epochs_to_run=1)
        snapshots[epoch] = submitted[epoch].value
        return submitted[epoch]

    trainer.append(make_trainer(evaluate))
    state = trainer[0].fit()
    assert [row.epoch for row in state.eval_history] == [0, 2, 4, 5]
    assert [row.result.success_rate for row in state.eval_history] == [snapshots[e] for e in (0, 2, 4, 5)]
    assert len(set(snapshots.values())) == 4  # four different weights, each evaluation its own epoch's
    assert not submitted[0].waited and not submitted[2].waited  # ended while the next epoch trained
    assert submitted[5].waited  # the last one is waited for at the end
    run_dir = RunDir.of(tmp_path / "runs", RunIdentity("s", "t", "dp", "smoke", 0))
    assert [row["epoch"] for row in eval_log(run_dir)] == [0, 2, 4, 5]


def test_a_checkpoint_written_while_its_evaluation_ran_is_evaluated_again_on_resume(setup):
    make_trainer, tmp_path = setup
    trainer: list = []
    calls = []

    def evaluate(policy, epoch):
        calls.append(epoch)
        return Running(trainer, policy.state_dict(), epochs_to_run=5)  # still running at the crash

    def crash_after_two(epoch):
        if epoch == 2:
            raise Crash()

    trainer.append(make_trainer(evaluate, crash_after_two))
    with pytest.raises(Crash):
        trainer[0].fit()
    run_dir = RunDir.of(tmp_path / "runs", RunIdentity("s", "t", "dp", "smoke", 0))
    assert calls == [0, 2]
    # Epoch 0's result was waited for before epoch 1's checkpoint; epoch 2's was still running at its own.
    assert [row["epoch"] for row in eval_log(run_dir)] == [0]
    resumed = make_trainer(lambda policy, epoch: calls.append(epoch) or EvalResult(0.5))
    state = resumed.fit()
    assert calls == [0, 2, 2, 4, 5]  # epoch 2 again, from the checkpoint's weights, before training on
    assert [row.epoch for row in state.eval_history] == [0, 2, 4, 5]


def test_the_work_wall_time_counts_an_overlapping_evaluation_once_and_adds_up_over_sessions(setup):
    """An evaluation beside the epochs (`eval.overlap`) reports its own seconds; summing them with the epochs'
    counts that time twice. The run's wall time of work is fit()'s clock, kept in each checkpoint and
    carried over a resume; work after the last checkpoint, lost to the crash, is not in it."""
    import time

    make_trainer, tmp_path = setup
    hour = EvalResult(0.5, seconds=3600.0)  # as an evaluation that ran an hour beside training would report

    def crash_after_three(epoch):
        if epoch == 3:
            raise Crash()

    first = make_trainer(lambda policy, epoch: hour, crash_after_three)
    started = time.perf_counter()
    with pytest.raises(Crash):
        first.fit()
    first_session = time.perf_counter() - started
    run_dir = RunDir.of(tmp_path / "runs", RunIdentity("s", "t", "dp", "smoke", 0))
    at_crash = torch.load(run_dir.checkpoint, weights_only=False)["work_wall_seconds"]
    assert 0 < at_crash <= first_session
    resumed = make_trainer(lambda policy, epoch: hour)
    started = time.perf_counter()
    state = resumed.fit()
    second_session = time.perf_counter() - started
    assert at_crash < state.work_wall_seconds <= at_crash + second_session
    summed = sum(row.seconds for row in state.train_history) + sum(row.result.seconds for row in state.eval_history)
    assert summed > 3 * 3600 > state.work_wall_seconds
    # A checkpoint older than the field: the run's wall time of work is not known.
    payload = torch.load(run_dir.checkpoint, weights_only=False)
    del payload["work_wall_seconds"]
    payload["epoch"] = 4
    torch.save(payload, run_dir.checkpoint)
    assert make_trainer(lambda policy, epoch: hour).fit().work_wall_seconds is None


def test_unreadable_checkpoint_is_a_clear_error(setup):
    from harness.errors import HarnessError

    make_trainer, tmp_path = setup
    run_dir = RunDir.of(tmp_path / "runs", RunIdentity("s", "t", "dp", "smoke", 0))
    run_dir.checkpoint.parent.mkdir(parents=True)
    run_dir.checkpoint.write_bytes(b"garbage")
    with pytest.raises(HarnessError, match="unreadable"):
        make_trainer(None).fit()
    assert run_dir.checkpoint.read_bytes() == b"garbage"  # nothing overwritten


def test_ema_copy_takes_excluded_parameters_from_the_live_model(tmp_path):
    config = resolve("smoke", "metaworld", "h3dp")
    context = policy_context_for_tests(config, (1.4, 2.6))
    dataset = write_random_store(tmp_path / "d.zarr", config.image_size, episodes=1, length=8)
    policy = build_policy(config, context)
    policy.fit_normalizer(compute_stats(dataset, ("action", "proprio")))
    train = dataclasses.replace(config.train, batch_size=2)  # several steps, so the EMA lags the live weights
    trainer = Trainer(policy, WindowSampler(dataset, WindowSpec(2, 2, 4), policy.obs_keys), train,
                      RunDir.of(tmp_path / "runs", RunIdentity("s", "t", "h3dp", "smoke", 0)), seed=0, progress=False)
    trainer._train_epoch(type("Bar", (), {"update": lambda *a: None, "set_postfix": lambda *a, **k: None})())
    ema_policy = trainer.eval_policy()
    torch.testing.assert_close(ema_policy.quantizer.codebooks, policy.quantizer.codebooks)
    assert not torch.equal(ema_policy.encoder.net[0].weight, policy.encoder.net[0].weight)  # averaged
