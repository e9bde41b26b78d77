"""Chunk execution: synchronous (predict, execute T_a), asynchronous (a background thread keeps
predicting) and ACT-style temporal ensembling, checked on a policy whose chunks encode the step
they were predicted at, so every executed action says which prediction it came from."""

import threading
import time

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from harness.budgets import WindowSpec  # noqa: E402
from harness.evaluate.executors import ChunkActor, Execution  # noqa: E402

T_O, T_A, T_P = 2, 2, 4
SPEC = WindowSpec(T_O, T_A, T_P)


class StepEncodingPolicy:
    """predict_action -> chunk[j] = 100 * (step of the newest frame) + j (j = 0 .. T_p-1)."""

    obs_keys = ("proprio",)

    def __init__(self, delay: float = 0.0):
        self.delay, self.calls, self.thread_names = delay, [], set()

    def predict_action(self, batch):
        step = int(batch["proprio"][0, -1, 0])
        self.calls.append(step)
        self.thread_names.add(threading.current_thread().name)
        if self.delay:
            time.sleep(self.delay)
        return (100.0 * step + torch.arange(T_P, dtype=torch.float32)).view(1, T_P, 1)

    def reset(self):
        pass


def run(actor, steps: int, step_seconds: float = 0.0) -> list[float]:
    actor.reset()
    actions = []
    try:
        for step in range(steps):
            actions.append(float(actor({"proprio": np.array([step], dtype=np.float32)})[0]))
            time.sleep(step_seconds)
    finally:
        actor.close()
    return actions


def test_sync_predicts_every_t_a_steps_and_executes_the_current_steps_actions():
    policy = StepEncodingPolicy()
    actions = run(ChunkActor(policy, SPEC), 6)
    assert policy.calls == [0, 2, 4]
    # Chunk from step s: index T_o-1 is step s itself, then s+1.
    assert actions == [1.0, 2.0, 201.0, 202.0, 401.0, 402.0]


def test_temporal_ensembling_weights_overlapping_chunks_like_act():
    m = 0.5
    actions = run(ChunkActor(StepEncodingPolicy(), SPEC, Execution(temporal_ensemble=m)), 4)
    # Step 2 is covered by the chunk of step 0 (its last action, 3.0) and the chunk of step 2 (201.0);
    # the oldest chunk has weight exp(0) = 1, the next exp(-m).
    expected_step2 = (1.0 * 3.0 + np.exp(-m) * 201.0) / (1.0 + np.exp(-m))
    np.testing.assert_allclose(actions, [1.0, 2.0, expected_step2, 202.0])


def test_async_predicts_in_the_background_and_never_acts_from_the_future():
    # A prediction takes 10x a step, so one prediction per step would need every step of the acting
    # thread to stall for 0.1 s: the bound below holds on a loaded machine too.
    policy = StepEncodingPolicy(delay=0.1)
    actions = run(ChunkActor(policy, SPEC, Execution(asynchronous=True)), 12, step_seconds=0.01)
    assert "MainThread" not in policy.thread_names  # inference ran on the worker thread
    for step, action in enumerate(actions):
        source, offset = divmod(int(round(action)), 100)
        assert source <= step and offset == T_O - 1 + (step - source)  # aligned to its own observation step
        assert step - source <= T_P - T_O  # within the predicted horizon
    assert len(policy.calls) < 12  # not one blocking prediction per step


def test_worker_errors_reach_the_acting_thread():
    class Broken(StepEncodingPolicy):
        def predict_action(self, batch):
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        run(ChunkActor(Broken(), SPEC, Execution(asynchronous=True)), 3)
