"""Devices and precision on this CPU machine: flags checked before any work, bf16/fp16 autocast
training paths, fp32 weights, loss and EMA, and checkpoints that load anywhere."""

import dataclasses

import pytest
from helpers import policy_context_for_tests, require_torch_extra, write_random_store

torch = require_torch_extra()

from harness.budgets import resolve  # noqa: E402
from harness.cli import main  # noqa: E402
from harness.data.demo_store import DemoDataset  # noqa: E402
from harness.data.sampler import WindowSampler, compute_stats  # noqa: E402
from harness.devices import autocast, check_device_spec, resolve_device  # noqa: E402
from harness.errors import HarnessError  # noqa: E402
from harness.policy_factory import build_policy  # noqa: E402
from harness.runs import RunDir, RunIdentity  # noqa: E402
from harness.train.trainer import Trainer  # noqa: E402

NO_CUDA = not torch.cuda.is_available()


def test_auto_is_the_cpu_here_and_bad_spellings_are_refused():
    if NO_CUDA:
        assert resolve_device("auto") == torch.device("cpu")
    for bad in ("gpu", "cuda:x", "cuda:", "tpu"):
        with pytest.raises(HarnessError, match="expected auto, cpu, cuda or cuda:N"):
            check_device_spec(bad)


@pytest.mark.skipif(not NO_CUDA, reason="checks the error on a machine without CUDA")
@pytest.mark.parametrize("argv", [
    ["train", "--suite", "smoke", "--task", "button-press-topdown", "--policy", "dp", "--device", "cuda"],
    ["run", "--suite", "smoke", "--device", "cuda:0"],
    ["eval", "--run", "somewhere", "--device", "cuda"],
    ["bench", "inference", "--device", "cuda"],
])
def test_cuda_without_cuda_is_one_error_line_before_any_work(tmp_path, capsys, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "CUDA is not available on this machine" in err[0], err
    assert list(tmp_path.iterdir()) == []


def _trainer(tmp_path, precision: str, epochs: int = 2, name: str = "run"):
    config = resolve("smoke", "metaworld", "h3dp")
    config = dataclasses.replace(config, train=dataclasses.replace(config.train, epochs=epochs, precision=precision,
                                                                   batch_size=8))
    store = tmp_path / "d.zarr"
    dataset = DemoDataset(store) if store.exists() else write_random_store(store, config.image_size, episodes=1)
    torch.manual_seed(0)
    policy = build_policy(config, policy_context_for_tests(config))
    policy.fit_normalizer(compute_stats(dataset, ("action", "proprio")))
    run_dir = RunDir.of(tmp_path / "runs", RunIdentity("s", "t", name, "smoke", 0))
    return Trainer(policy, WindowSampler(dataset, config.horizons, policy.obs_keys), config.train, run_dir, seed=0,
                   progress=False, config_hash=precision, device="cpu"), run_dir


@pytest.mark.parametrize("precision", ["bf16", "fp16"])
def test_reduced_precision_trains_on_the_cpu_with_fp32_weights_loss_and_ema(tmp_path, precision):
    trainer, run_dir = _trainer(tmp_path, precision)
    seen = []
    original = trainer.policy.compute_loss

    def spy(batch):
        loss, metrics = original(batch)
        seen.append(torch.is_autocast_enabled("cpu") and torch.get_autocast_dtype("cpu"))
        return loss, metrics

    trainer.policy.compute_loss = spy
    state = trainer.fit()
    assert seen and all(dtype == (torch.bfloat16 if precision == "bf16" else torch.float16) for dtype in seen)
    losses = [row.metrics["loss"] for row in state.train_history]
    assert all(loss == loss and loss < 1e3 for loss in losses)  # finite
    assert all(p.dtype == torch.float32 for p in trainer.policy.parameters())
    assert all(p.dtype == torch.float32 for p in trainer.eval_policy().parameters())
    payload = torch.load(run_dir.checkpoint, map_location="cpu", weights_only=False)
    assert payload["precision"] == precision
    tensors = [v for v in payload["policy"].values() if v.is_floating_point()]
    assert tensors and all(v.dtype == torch.float32 and v.device.type == "cpu" for v in tensors)
    assert bool(payload["scaler"]) == (precision == "fp16")  # only fp16 scales its loss


def test_weights_trained_in_bf16_load_into_an_fp32_policy_and_predict_the_same(tmp_path):
    trainer, run_dir = _trainer(tmp_path, "bf16", epochs=1)
    trainer.fit()
    weights = {k: v.detach().cpu() for k, v in trainer.eval_policy().state_dict().items()}
    fresh, _ = _trainer(tmp_path, "fp32", epochs=1, name="other")
    fresh.policy.load_state_dict(weights)
    obs = {"rgb": torch.randint(0, 255, (1, 2, 48, 48, 3), dtype=torch.uint8), "depth": 1 + torch.rand(1, 2, 48, 48),
           "proprio": torch.rand(1, 2, 4)}
    shipped = trainer.eval_policy().eval()
    torch.manual_seed(1)
    expected = shipped.predict_action(obs)
    torch.manual_seed(1)
    assert torch.equal(fresh.policy.eval().predict_action(obs), expected)


def test_autocast_is_a_no_op_in_fp32():
    with autocast(torch.device("cpu"), "fp32"):
        assert not torch.is_autocast_enabled("cpu")
