"""Vision reliance (harness.evaluate.vision): the blind control scores exactly 0, a policy that can
only act from its images scores clearly above 0 once it has learnt them, H3DP is measured per
denoising stage, every method is probed on the same held-out windows, and probing changes nothing
in training."""

import dataclasses

import numpy as np
import pytest

from harness.budgets import VisionProbeConfig, resolve
from harness.data.demo_store import DemoDataset
from harness.errors import HarnessError
from tests.helpers import (
    assert_learns_on_fixed_batch,
    policy_context_for_tests,
    require_torch_extra,
    write_random_store,
)

torch = require_torch_extra()

from harness.evaluate.vision import HeldOutWindows, derangement, measure  # noqa: E402
from harness.policy_factory import build_policy  # noqa: E402

SIZE = (32, 32)
PROBE = VisionProbeConfig(demos=1, windows=24, shuffles=3, batch_size=8)


def policy_and_windows(tmp_path, policy: str, **options):
    config = resolve("smoke", "metaworld", policy)
    config = dataclasses.replace(config, image_size=SIZE, policy_options={**config.policy_options, **options})
    store = tmp_path / "store.zarr"
    dataset = DemoDataset(store) if store.exists() else write_random_store(store, SIZE)
    torch.manual_seed(0)
    model = build_policy(config, policy_context_for_tests(config))
    model.fit_normalizer({key: {"min": np.zeros(4), "max": np.ones(4), "mean": np.full(4, 0.5),
                                "std": np.full(4, 0.3)} for key in ("action", "proprio")})
    return model, HeldOutWindows.from_dataset(dataset, config.horizons, model.obs_keys, PROBE)


def test_the_blind_control_reads_no_images_and_its_reliance_is_exactly_zero(tmp_path):
    blind, windows = policy_and_windows(tmp_path, "dp-blind")
    assert blind.obs_keys == ("proprio",) and blind.visual_keys == () and blind.encoder is None
    probe = measure(blind, windows, PROBE, epoch=0, step=0)
    assert probe.reliance == 0.0 and probe.reliance_std == 0.0 and probe.loss_true > 0
    assert probe.feature_std is None and probe.reliance_by_stage == ()


def write_spot_store(path, episodes: int = 4, length: int = 6) -> DemoDataset:
    """Frames whose one bright square sits where the frame's action says (x, y = its first two
    entries): the action can be read off the image, and off nothing else."""
    from harness.data.demo_store import DemoWriter

    rng = np.random.default_rng(1)
    h, w = SIZE
    with DemoWriter(path, {}) as writer:
        for episode in range(episodes):
            action = rng.random((length, 4), dtype=np.float32)
            rgb = np.zeros((length, h, w, 3), dtype=np.uint8)
            for t, (x, y) in enumerate(action[:, :2]):
                row, col = 4 + int(y * (h - 12)), 4 + int(x * (w - 12))
                rgb[t, row:row + 4, col:col + 4] = 255
            writer.add_episode({"rgb": rgb, "depth": np.ones((length, h, w), dtype=np.float32),
                                "proprio": np.zeros((length, 4), dtype=np.float32), "action": action}, seed=episode)
        writer.commit()
    return DemoDataset(path)


@pytest.mark.slow  # trains each image policy until it acts from its images
@pytest.mark.parametrize("policy", ["dp", "h3dp"])
def test_reliance_is_clearly_positive_for_a_policy_that_acts_from_its_images(tmp_path, policy):
    """A policy fitted to actions that only the images tell (a bright square placed by the action)
    must read them off the images: shuffling the images between windows raises its loss. Before the
    fit the same measure reads ~0, so it cannot pass by itself. (Measured, DP: reliance stays ~0 for
    the first ~250 steps, while the loss halves by learning the actions' spread alone, then rises to
    +0.6 by step 300 and +2.6 by 500: the shortcut first, vision after. H3DP: +2.7 by 500 steps at
    its default alpha = 0.1; at alpha = 1.0 it read 0.000 after 1,000 steps.)"""
    seeing, _ = policy_and_windows(tmp_path, policy, use_proprio=False)
    windows = HeldOutWindows.from_dataset(write_spot_store(tmp_path / "spots.zarr"),
                                          resolve("smoke", "metaworld", policy).horizons, seeing.obs_keys, PROBE)
    before = measure(seeing, windows, PROBE, epoch=0, step=0)
    seeing.train()
    assert_learns_on_fixed_batch(seeing, windows.batch, steps=500, lr=1e-3, ratio=0.5)
    after = measure(seeing, windows, PROBE, epoch=1, step=450)
    assert after.reliance > 0.2 > abs(before.reliance), (before, after)
    assert after.feature_std is not None and after.feature_std > 0


def test_h3dp_is_probed_per_denoising_stage_and_the_probe_leaves_training_rng_alone(tmp_path):
    h3dp, windows = policy_and_windows(tmp_path, "h3dp")
    state = torch.get_rng_state()
    h3dp.train()
    probe = measure(h3dp, windows, PROBE, epoch=0, step=0)
    assert torch.equal(torch.get_rng_state(), state) and h3dp.training  # given back as it was
    assert len(probe.reliance_by_stage) == len(h3dp.config.scales) and probe.windows == 24
    flat, _ = policy_and_windows(tmp_path, "h3dp-no-hierarchical")
    assert measure(flat, windows, PROBE, epoch=0, step=0).reliance_by_stage == ()


def test_every_method_is_probed_on_the_same_windows(tmp_path):
    dp, dp_windows = policy_and_windows(tmp_path, "dp")
    h3dp, h3dp_windows = policy_and_windows(tmp_path, "h3dp")
    assert torch.equal(dp_windows.batch["action"], h3dp_windows.batch["action"])
    assert torch.equal(dp_windows.batch["rgb"], h3dp_windows.batch["rgb"]) and "depth" in h3dp_windows.batch


def test_a_derangement_moves_every_window():
    rng = np.random.default_rng(0)
    for n in (2, 3, 10, 256):
        order = derangement(n, rng)
        assert sorted(order) == list(range(n)) and not (order == np.arange(n)).any()


def test_the_probe_must_read_held_out_demonstrations():
    config = resolve("cpu", "metaworld", "dp")
    assert config.vision_probe is not None and config.vision_probe.demo_seed != config.demo_seed
    with pytest.raises(HarnessError, match="held-out"):
        from harness.schema import from_mapping

        from_mapping(type(config), {**{f.name: getattr(config, f.name) for f in dataclasses.fields(config)},
                                    "vision_probe": dataclasses.replace(config.vision_probe, demo_seed=0)}, "test")
    # A config without a probe keeps the JSON form (and the hash) of the records written before it.
    assert "vision_probe" not in dataclasses.replace(config, vision_probe=None).to_dict()


def test_the_shortcut_levers_are_options_of_every_image_method(tmp_path):
    """`visual_norm` puts a LayerNorm on the visual condition, `proprio_dropout` zeroes a sample's
    proprioception with probability p in training only; both are off by default and checked."""
    from policies.common.proprio import drop_proprio

    for policy in ("dp", "dp_depth", "h3dp"):
        plain, _ = policy_and_windows(tmp_path, policy)
        levered, windows = policy_and_windows(tmp_path, policy, visual_norm=True, proprio_dropout=0.5)
        norms = [m for m in levered.modules() if isinstance(m, torch.nn.LayerNorm)]
        assert len(norms) == len([m for m in plain.modules() if isinstance(m, torch.nn.LayerNorm)]) + 1, policy
        levered.eval()
        features = levered.visual_features({k: v[:8] for k, v in windows.batch.items()})
        assert torch.allclose(features.view(8 * 2, -1).mean(-1), torch.zeros(16), atol=1e-4)  # normalised per step
    proprio = torch.ones(10_000, 8)
    kept = drop_proprio(proprio, 0.5, training=True)[:, 0]
    assert 0.45 < float(kept.mean()) < 0.55 and set(kept.tolist()) == {0.0, 1.0}
    assert torch.equal(drop_proprio(proprio, 0.5, training=False), proprio)
    for bad in (float("nan"), 1.0, -0.1):
        with pytest.raises(HarnessError, match="proprio_dropout"):
            policy_and_windows(tmp_path, "dp", proprio_dropout=bad)


def test_p_masking_is_one_lever_of_every_image_method(tmp_path):
    """`proprio_mask` (the H3DP paper's p-masking, Appendix D.3) drops proprioception with p = 1 - t/T:
    at the start of training the condition does not depend on it, at the end it always does, and an
    evaluation always sees it; DP, DP (w/ depth) and H3DP share the one implementation."""
    from policies.common.proprio import mask_proprio

    def condition(policy, batch):
        torch.manual_seed(1)  # the same random crop for both calls
        cond = policy.encode(batch)
        return torch.cat(cond[0], dim=-1) if isinstance(cond, tuple) else cond  # H3DP: a condition per scale

    for name in ("dp", "dp_depth", "h3dp"):
        policy, windows = policy_and_windows(tmp_path, name, proprio_mask=True)
        batch = {key: value[:16] for key, value in windows.batch.items()}
        moved = {**batch, "proprio": batch["proprio"] + 0.5}
        policy.train()
        policy.set_training_progress(0.0)
        assert torch.equal(condition(policy, batch), condition(policy, moved)), name
        policy.set_training_progress(1.0)
        assert not torch.equal(condition(policy, batch), condition(policy, moved)), name
        policy.eval()
        policy.set_training_progress(0.0)
        assert not torch.equal(condition(policy, batch), condition(policy, moved)), name
    proprio = torch.ones(10_000, 8)
    kept = mask_proprio(proprio, dropout=0.0, scheduled=True, progress=0.3, training=True)[:, 0]
    assert 0.27 < float(kept.mean()) < 0.33  # p = 0.7 at 30% of training
    with pytest.raises(HarnessError, match="proprio_mask .* needs both inputs"):
        policy_and_windows(tmp_path, "dp-blind", proprio_mask=True)


def test_a_report_of_the_blind_control_alone_shows_it_as_a_method(tmp_path, capsys):
    """The blind control is a control, not an ablation: a report of its runs alone has it in the
    summary (it used to find no method and fail), with its reliance of exactly 0 in the vision table."""
    from pathlib import Path

    from helpers import copy_run_as_current_code

    from harness.cli import main

    committed = (Path(__file__).resolve().parent.parent / "results" / "first_command" / "alone_fresh_data" / "smoke"
                 / "button-press-topdown" / "dp-blind" / "quick" / "seed_0")
    copy_run_as_current_code(committed, tmp_path / "runs" / "smoke" / "button-press-topdown" / "dp-blind" / "quick"
                             / "seed_0")
    assert main(["report", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "out"), "--table",
                 "summary,per_task"]) == 0
    summary = (tmp_path / "out" / "summary.md").read_text()
    assert "| DP (blind: proprioception only) [ours, quick] | 40.0 |" in summary, summary
    assert "| button-press-topdown | DP (blind: proprioception only) [ours, quick] | +0.000 (n=1) | 40.0 |" in (
        tmp_path / "out" / "vision_smoke.md").read_text()
    capsys.readouterr()


def test_each_input_is_shuffled_alone_and_a_key_the_same_in_every_window_moves_nothing(tmp_path):
    """`harness analyze reliance`'s groups: each key alone, then the visual keys together. Shuffling
    only a key whose value is the same in every window (the spot store's depth, all ones) leaves the
    loss as it was, to the digit; shuffling the images moves it: only the keys named are moved."""
    from harness.evaluate.vision import shuffle_reliance
    from harness.report.input_reliance import key_groups

    assert key_groups(("rgb", "depth", "proprio"), ("rgb", "depth")) == [
        ("rgb",), ("depth",), ("proprio",), ("rgb", "depth")]
    assert key_groups(("rgb", "proprio"), ("rgb",)) == [("rgb",), ("proprio",)]
    assert key_groups(("proprio",), ()) == [("proprio",)]
    dp_depth, _ = policy_and_windows(tmp_path, "dp_depth")
    windows = HeldOutWindows.from_dataset(write_spot_store(tmp_path / "spots.zarr"),
                                          resolve("smoke", "metaworld", "dp_depth").horizons, dp_depth.obs_keys, PROBE)
    depth, rgb, both = shuffle_reliance(dp_depth, windows, PROBE, [("depth",), ("rgb",), dp_depth.visual_keys])
    assert depth.reliance == 0.0
    assert rgb.reliance != 0.0
    # with the depth the same everywhere, shuffling it beside the images changes nothing either
    assert both == rgb
