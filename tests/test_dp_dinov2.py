"""DP-DINOv2: timm-layout ViT-S/14 whose checkpoints (timm safetensors, Meta .pth) load as is;
missing weights fail with one clear message unless random initialisation is asked for, which the
run record and the report then state."""

import dataclasses

import numpy as np
import pytest
from helpers import assert_learns_on_fixed_batch, policy_context_for_tests, require_torch_extra

torch = require_torch_extra()

from harness.budgets import parse_options, resolve, with_options  # noqa: E402
from harness.errors import HarnessError  # noqa: E402
from harness.policy_factory import build_policy  # noqa: E402
from harness.report.load import provenance_note  # noqa: E402
from harness.report.tables import method_key  # noqa: E402
from policies.dp_dinov2.dinov2_vit import TIMM_REPO, DinoV2ViTS14  # noqa: E402


@pytest.fixture()
def no_caches(tmp_path, monkeypatch):
    monkeypatch.delenv("H3DP_DINOV2_WEIGHTS", raising=False)
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    monkeypatch.delenv("HF_HUB_CACHE", raising=False)
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    return tmp_path


def build(weights: str | None = None):
    config = resolve("smoke", "metaworld", "dp_dinov2")
    if weights is not None:
        config = with_options(config, parse_options([f"dp_dinov2.weights={weights}"]))
    torch.manual_seed(0)
    return build_policy(config, policy_context_for_tests(config, (1.0, 2.2))), config


def test_vit_s14_has_dinov2s_size_and_timms_parameter_names():
    vit = DinoV2ViTS14()
    assert 21e6 < sum(p.numel() for p in vit.parameters()) < 23e6  # paper: ~21M
    names = set(vit.state_dict())
    assert {"cls_token", "pos_embed", "patch_embed.proj.weight", "blocks.11.attn.qkv.weight", "blocks.0.ls1.gamma",
            "blocks.0.mlp.fc2.bias", "norm.weight"} <= names
    assert vit.pos_embed.shape == (1, 1 + 37 * 37, 384)
    images = torch.rand(2, 3, 84, 84)
    assert vit(images).shape == (2, 384)
    # At the pretraining grid the position embeddings are used as stored.
    torch.testing.assert_close(vit.position_embedding(37), vit.pos_embed)


def test_missing_weights_fail_with_one_clear_message(no_caches):
    with pytest.raises(HarnessError, match=r"weights not found.*weights=random"):
        build()
    with pytest.raises(HarnessError, match="does not exist"):
        build(str(no_caches / "nope.safetensors"))


def test_timm_hub_cache_and_meta_checkpoints_load(no_caches, monkeypatch):
    from safetensors.torch import save_file

    torch.manual_seed(1)
    reference = DinoV2ViTS14()
    snapshot = no_caches / "hf" / "hub" / TIMM_REPO / "snapshots" / "abc123"
    snapshot.mkdir(parents=True)
    save_file({k: v.contiguous() for k, v in reference.state_dict().items()}, str(snapshot / "model.safetensors"))
    policy, _ = build()
    for key, value in reference.state_dict().items():
        torch.testing.assert_close(policy.encoder.vit.state_dict()[key], value)
    record = policy.provenance()
    assert record["encoder_weights"].endswith("model.safetensors") and len(record["encoder_weights_sha256"]) == 64
    assert provenance_note(record) == ""

    meta = no_caches / "dinov2_vits14_pretrain.pth"  # Meta's file carries a mask token timm drops
    torch.save({**reference.state_dict(), "mask_token": torch.zeros(1, 384)}, meta)
    monkeypatch.setenv("H3DP_DINOV2_WEIGHTS", str(meta))
    policy, _ = build()
    torch.testing.assert_close(policy.encoder.vit.pos_embed, reference.pos_embed)

    torch.save({"something.else": torch.zeros(3)}, meta)
    with pytest.raises(HarnessError, match="not a DINOv2 ViT-S/14 checkpoint"):
        build()


def test_random_initialisation_is_explicit_recorded_and_labelled(no_caches):
    policy, config = build("random")
    assert config.policy_options["weights"] == "random"
    record = policy.provenance()
    assert record["encoder_weights"] == "random"
    assert method_key("dp_dinov2", "smoke", provenance_note(record)).label() == "DP-DINOv2 (random init) [ours, smoke]"
    assert config.hash() != resolve("smoke", "metaworld", "dp_dinov2").hash()


@pytest.mark.slow  # optimiser steps through a ViT-S/14
def test_learns_on_a_fixed_batch_at_a_non_patch_multiple_image_size(no_caches):
    policy, config = build("random")
    policy.fit_normalizer({"action": {"min": -np.ones(4), "max": np.ones(4)},
                           "proprio": {"min": -np.ones(4), "max": np.ones(4)}})
    h, w = config.image_size  # 48 px, cropped to 43, resized to the ViT's 42
    batch = {"rgb": torch.randint(0, 255, (4, 2, h, w, 3), dtype=torch.uint8), "proprio": torch.randn(4, 2, 4),
             "action": torch.rand(4, 4, 4) * 2 - 1}
    assert_learns_on_fixed_batch(policy, batch, steps=60, lr=1e-3)


def test_bad_option_flags_are_one_line_errors():
    with pytest.raises(HarnessError, match="POLICY.KEY=VALUE"):
        parse_options(["weights=random"])
    config = resolve("smoke", "metaworld", "dp_dinov2")
    bad = with_options(config, parse_options(["dp_dinov2.input_size=50"]))
    with pytest.raises(HarnessError, match="multiple of the patch size"):
        build_policy(bad, policy_context_for_tests(bad, (1.0, 2.2)))
    assert dataclasses.asdict(with_options(config, {"dp": {"feature_dim": 8}})) == dataclasses.asdict(config)
