"""Protocol fidelity of the policies (issue 12): where the reverse process starts and ends, how each
stage of H3DP's hierarchical generation shares the steps, and the baselines as their authors built
them (Diffusion Policy's image range and keypoint head, its U-Net widths, DP3's point-cloud
normalisation and state MLP, CARP's per-dimension tokenizer, the normaliser's constant dimensions).
Each test fails on the behaviour it replaced."""

import copy
import dataclasses

import numpy as np
import pytest
from helpers import policy_context_for_tests, require_torch_extra

torch = require_torch_extra()

import torch.nn.functional as F  # noqa: E402
from torch import nn  # noqa: E402

from harness.budgets import resolve  # noqa: E402
from harness.errors import HarnessError  # noqa: E402
from harness.policy_factory import build_policy  # noqa: E402
from policies.common.diffusion import DiffusionConfig, make_scheduler, record_trajectory, sample  # noqa: E402
from policies.common.multiscale_vq import MultiScaleQuantizer  # noqa: E402
from policies.common.normalizer import Normalizer  # noqa: E402
from policies.common.vision import KEYPOINTS, make_encoder  # noqa: E402
from policies.h3dp.modeling_h3dp import stage_index  # noqa: E402

UNIT = {"min": -np.ones(4), "max": np.ones(4)}
PAPER_BOUNDARIES = (0.0, 0.4, 0.6, 0.8, 1.0)
# (T, inference steps, sampler) of every budget: smoke 20/4, cpu 50/10 (DP3 too), paper 50/20
# (Meta-World, Adroit), DP3's paper 100/10, ManiSkill/RoboTwin 100/100 DDPM.
BUDGET_SAMPLERS = [(20, 4, "ddim"), (50, 10, "ddim"), (50, 20, "ddim"), (100, 10, "ddim"), (100, 100, "ddpm")]


def build(policy_name: str, budget: str = "smoke", **options):
    config = resolve(budget, "metaworld", policy_name)
    config = dataclasses.replace(config, policy_options={**config.policy_options, **options})
    torch.manual_seed(0)
    return build_policy(config, policy_context_for_tests(config, (1.4, 5.0))), config


def visited_timesteps(train: int, inference: int, sampler: str, **options) -> list[int]:
    """The timesteps `sample` hands the denoiser, in order."""
    scheduler = make_scheduler(DiffusionConfig(train_timesteps=train, inference_timesteps=inference, sampler=sampler,
                                               **options))
    with record_trajectory() as steps:
        sample(lambda a, t: torch.zeros_like(a), (1, 4, 2), scheduler, inference,
               generator=torch.Generator().manual_seed(0))
    return [t for t, _ in steps if t >= 0]


# --- 1. where the reverse process starts and ends --------------------------------------------------

@pytest.mark.parametrize("train, inference, sampler", [*BUDGET_SAMPLERS, (50, 20, "ddpm"), (100, 10, "ddpm")])
def test_every_sampler_runs_from_the_last_timestep_to_zero(train, inference, sampler):
    visited = visited_timesteps(train, inference, sampler)
    assert visited[0] == train - 1 and visited[-1] == 0  # diffusers' default "leading": 38 .. 0 for 50/20
    assert len(visited) == inference and visited == sorted(set(visited), reverse=True)


def test_the_old_spacing_stays_a_named_option():
    assert visited_timesteps(50, 20, "ddim", timestep_spacing="leading")[0] == 38
    assert visited_timesteps(50, 10, "ddim", timestep_spacing="trailing")[0] == 49
    with pytest.raises(ValueError, match="timestep_spacing"):
        DiffusionConfig(timestep_spacing="uniform")


@pytest.mark.parametrize("prediction_type", ["epsilon", "sample"])
def test_ddim_lands_each_step_on_the_next_visited_noise_level(prediction_type):
    """With an exact prediction a DDIM step from t must give the clean chunk noised to the next visited
    timestep (after the last one: the clean chunk). T = 50, 20 steps is an uneven grid (steps of 2 and
    3); diffusers' DDIM would step to t - 2 every time."""
    scheduler = make_scheduler(DiffusionConfig(train_timesteps=50, inference_timesteps=20,
                                               prediction_type=prediction_type))
    scheduler.set_timesteps(20)
    clean = torch.rand(3, 4, 2) * 1.6 - 0.8
    noise = torch.randn(3, 4, 2, generator=torch.Generator().manual_seed(0))
    grid = [int(t) for t in scheduler.timesteps]
    assert len({a - b for a, b in zip(grid, grid[1:], strict=False)}) > 1  # the grid is uneven

    def noised(t):
        return scheduler.add_noise(clean, noise, torch.tensor([t])) if t >= 0 else clean

    for t, t_next in zip(grid, [*grid[1:], -1], strict=True):
        prediction = noise if prediction_type == "epsilon" else clean
        torch.testing.assert_close(scheduler.step(prediction, t, noised(t)).prev_sample, noised(t_next),
                                   rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("prediction_type", ["epsilon", "sample"])
def test_ddim_step_is_diffusers_own_on_an_even_grid(prediction_type):
    from diffusers import DDIMScheduler

    config = DiffusionConfig(train_timesteps=50, inference_timesteps=10, prediction_type=prediction_type,
                             timestep_spacing="leading")
    ours = make_scheduler(config)
    reference = DDIMScheduler(num_train_timesteps=50, beta_schedule="squaredcos_cap_v2", clip_sample=True,
                              prediction_type=prediction_type, set_alpha_to_one=True, steps_offset=0)
    ours.set_timesteps(10)
    reference.set_timesteps(10)
    generator = torch.Generator().manual_seed(0)
    for t in reference.timesteps:
        a_t, output = torch.randn(2, 4, 3, generator=generator) * 2, torch.randn(2, 4, 3, generator=generator) * 2
        torch.testing.assert_close(ours.step(output, t, a_t).prev_sample, reference.step(output, t, a_t).prev_sample)


@pytest.mark.parametrize("train, inference, sampler", BUDGET_SAMPLERS)
def test_each_h3dp_stage_gets_its_share_of_the_steps(train, inference, sampler):
    stages = stage_index(torch.tensor(visited_timesteps(train, inference, sampler)), train, PAPER_BOUNDARIES).tolist()
    for k in range(len(PAPER_BOUNDARIES) - 1):
        share = inference * (PAPER_BOUNDARIES[k + 1] - PAPER_BOUNDARIES[k])
        assert abs(stages.count(k) - share) <= 1, (k, stages)
    assert stages == sorted(stages) and stages[0] == 0 and stages[-1] == len(PAPER_BOUNDARIES) - 2


def test_h3dp_inference_starts_on_the_coarsest_scale_from_pure_noise():
    policy, config = build("h3dp", "cpu")
    policy.fit_normalizer({"action": UNIT, "proprio": UNIT})
    policy.eval()
    h, w = config.image_size
    obs = {"rgb": torch.randint(0, 255, (1, 2, h, w, 3), dtype=torch.uint8), "depth": 1.4 + torch.rand(1, 2, h, w),
           "proprio": torch.zeros(1, 2, 4)}
    with record_trajectory() as steps:
        policy.predict_action(obs)
    visited = [t for t, _ in steps if t >= 0]
    assert visited[0] == config.diffusion["train_timesteps"] - 1 and visited[-1] == 0


# --- 3. Diffusion Policy as its authors built it ------------------------------------------------

@pytest.mark.parametrize("encoder", ["light", "resnet18"])
def test_dp_images_reach_the_encoder_in_minus_one_to_one(encoder):
    policy, config = build("dp", encoder=encoder)
    policy.fit_normalizer({"action": UNIT, "proprio": UNIT})
    first_conv = next(m for m in policy.encoder.modules() if isinstance(m, nn.Conv2d))
    seen = []
    first_conv.register_forward_hook(lambda module, inputs, output: seen.append(inputs[0].detach()))
    h, w = config.image_size
    for value in (0, 255):
        policy.encode({"rgb": torch.full((2, 2, h, w, 3), value, dtype=torch.uint8), "proprio": torch.zeros(2, 2, 4)})
    assert float(seen[0].max()) == -1.0 and float(seen[1].min()) == 1.0  # before: 0 and 1


@pytest.mark.parametrize("encoder", ["light", "resnet18"])
def test_dp_encoder_ends_in_robomimic_keypoints_and_a_linear_layer(encoder):
    module = make_encoder(encoder, 3, 48)
    head = list(module.pool.children())
    assert head[0].project.out_channels == KEYPOINTS == 32  # robomimic's num_kp
    assert isinstance(head[-1], nn.Linear) and (head[-1].in_features, head[-1].out_features) == (2 * KEYPOINTS, 48)
    assert module(torch.rand(2, 3, 64, 64)).shape == (2, 48)


@pytest.mark.parametrize("policy_name", ["dp", "dp_depth", "dp_dinov2", "dp3", "h3dp"])
def test_paper_budget_unets_have_the_official_widths(policy_name):
    options = resolve("paper", "metaworld", policy_name).policy_options
    assert tuple(options["down_dims"]) == (512, 1024, 2048)  # DP's and DP3's code; was (256, 512, 1024)
    assert options["kernel_size"] == 5 and options["step_embed_dim"] == 128


def test_normalizer_maps_a_constant_dimension_to_zero():
    normalizer = Normalizer({"action": 3})
    normalizer.fit({"action": {"min": np.array([-2.0, 0.0, 5.0]), "max": np.array([2.0, 1.0, 5.0])}})
    x = torch.tensor([[-2.0, 0.0, 5.0], [2.0, 1.0, 5.0]])
    y = normalizer.normalize("action", x)
    torch.testing.assert_close(y, torch.tensor([[-1.0, -1.0, 0.0], [1.0, 1.0, 0.0]]))  # before: -1 for the constant
    torch.testing.assert_close(normalizer.unnormalize("action", y), x)
    torch.testing.assert_close(normalizer.normalize("action", torch.tensor([5.5])[None].expand(1, 3))[0, 2],
                               torch.tensor(0.5))  # unit scale around the constant


# --- 3. DP3 -----------------------------------------------------------------------------------

def cloud_stats(low, high):
    return {"min": np.asarray(low, dtype=np.float64), "max": np.asarray(high, dtype=np.float64)}


def test_dp3_normalises_point_clouds_per_coordinate():
    policy, _ = build("dp3")
    assert policy.data_request.stats_keys == ("action", "proprio", "point_cloud_ideal")
    low, high = np.array([-0.5, 0.2, 0.01]), np.array([0.5, 0.9, 0.41])
    policy.fit_normalizer({"action": UNIT, "proprio": UNIT, "point_cloud_ideal": cloud_stats(low, high)})
    corners = torch.from_numpy(np.stack([low, high])).float()
    torch.testing.assert_close(policy.normalizer.normalize("point_cloud_ideal", corners),
                               torch.tensor([[-1.0] * 3, [1.0] * 3]))
    # The encoder sees normalised clouds: a cloud and its moved, stretched copy (fitted accordingly) encode alike.
    generator = torch.Generator().manual_seed(0)
    points = torch.from_numpy(low).float() + torch.rand(2, 2, 64, 3, generator=generator) * torch.from_numpy(
        high - low).float()
    obs = {"point_cloud_ideal": points, "proprio": torch.zeros(2, 2, 4)}
    reference = policy.encode(obs)
    scale, shift = np.array([2.0, 0.5, 3.0]), np.array([1.0, -2.0, 0.3])
    policy.fit_normalizer({"action": UNIT, "proprio": UNIT,
                           "point_cloud_ideal": cloud_stats(low * scale + shift, high * scale + shift)})
    moved = points * torch.from_numpy(scale).float() + torch.from_numpy(shift).float()
    torch.testing.assert_close(policy.encode({**obs, "point_cloud_ideal": moved}), reference, rtol=1e-4, atol=1e-4)


def test_dp3_gets_per_coordinate_cloud_limits_from_a_store(tmp_path):
    from harness.data.demo_store import DemoDataset, DemoWriter
    from harness.data.sampler import compute_stats

    rng = np.random.default_rng(0)
    low, high = np.array([-0.5, 0.2, 0.01]), np.array([0.5, 0.9, 0.41])
    with DemoWriter(tmp_path / "d.zarr", {}) as writer:
        for episode in range(2):
            writer.add_episode({"proprio": rng.random((6, 4), dtype=np.float32),
                                "action": rng.random((6, 4), dtype=np.float32),
                                "point_cloud_ideal": low + rng.random((6, 32, 3)) * (high - low)}, seed=episode)
        writer.commit()
    dataset = DemoDataset(tmp_path / "d.zarr")
    policy, _ = build("dp3")
    stats = compute_stats(dataset, policy.data_request.stats_keys)
    points = dataset.read("point_cloud_ideal", 0, dataset.n_frames).reshape(-1, 3)
    np.testing.assert_allclose(stats["point_cloud_ideal"]["min"], points.min(0), rtol=1e-6)
    np.testing.assert_allclose(stats["point_cloud_ideal"]["max"], points.max(0), rtol=1e-6)


def test_dp3_state_mlp_is_linear_relu_linear():
    policy, _ = build("dp3", state_widths=[64, 64])
    layers = list(policy.state_mlp)
    assert [type(m) for m in layers] == [nn.Linear, nn.ReLU, nn.Linear]  # before: a ReLU after the last Linear
    assert (layers[0].in_features, layers[0].out_features, layers[2].out_features) == (4, 64, 64)


# --- 3. CARP ----------------------------------------------------------------------------------

def carp(**options):
    policy, config = build("carp", **options)
    policy.fit_normalizer({"action": UNIT, "proprio": UNIT})
    return policy, config


def test_carp_tokenizes_each_action_dimension_with_its_own_vq_vae():
    policy, _ = carp()
    tokenizer, scales = policy.tokenizer, policy.config.scales
    tokenizer.eval()  # no codebook seeding or restarts between the calls compared
    assert policy.config.tokenizer == "per_dimension" and tokenizer.groups == 4
    assert tokenizer.quantizer.codebooks.shape[0] == 4  # one codebook per dimension
    chunks = torch.rand(5, 4, 4) * 2 - 1
    tokens = tokenizer.tokenize(chunks)
    assert [tuple(t.shape) for t in tokens] == [(5, 4 * length) for length in scales]
    # Changing one dimension changes only that dimension's tokens (position-major: index = p * A + d).
    changed = chunks.clone()
    changed[:, :, 2] = -changed[:, :, 2]
    for before, after in zip(tokens, tokenizer.tokenize(changed), strict=True):
        others = [i for i in range(before.shape[1]) if i % 4 != 2]
        assert torch.equal(before[:, others], after[:, others])
    # ... and decoding the per-dimension codes alone reproduces the tokenizer's own reconstruction.
    with torch.no_grad():
        reconstruction, _, _ = tokenizer(chunks)
        latent = sum(tokenizer.refine(k, index) for k, index in enumerate(tokens))
        torch.testing.assert_close(tokenizer.decode_latent(latent), reconstruction, rtol=1e-4, atol=1e-5)


def test_carp_transformer_is_causal_across_scales_of_every_dimension():
    policy, config = carp()
    policy.eval()
    h, w = config.image_size
    cond = policy.encode({"rgb": torch.randint(0, 255, (2, 2, h, w, 3), dtype=torch.uint8),
                          "proprio": torch.zeros(2, 2, 4)})
    inputs = policy.scale_inputs(policy.tokenizer.tokenize(torch.rand(2, 4, 4) * 2 - 1)[:-1])
    assert [x.shape[1] for x in inputs] == [4 * length for length in policy.config.scales[1:]]
    base = policy.transformer(cond, inputs)
    assert base.shape[1] == 4 * sum(policy.config.scales)
    other = policy.transformer(cond, [inputs[0], inputs[1] + 5.0, inputs[2]])  # scale 3's inputs
    seen_before = 4 * (policy.config.scales[0] + policy.config.scales[1])
    torch.testing.assert_close(other[:, :seen_before], base[:, :seen_before])
    assert not torch.allclose(other[:, seen_before:seen_before + 4 * policy.config.scales[2]],
                              base[:, seen_before:seen_before + 4 * policy.config.scales[2]])


def test_carp_looks_codes_up_by_cosine_similarity():
    assert carp()[0].tokenizer.quantizer.similarity == "cosine"
    quantizer = MultiScaleQuantizer(1, 2, 2, ((1, 1),), beta=0.25, similarity="cosine")
    with torch.no_grad():
        quantizer.codebooks[0] = torch.tensor([[10.0, 0.0], [0.0, 0.9]])
    vector = torch.tensor([1.0, 0.1]).view(1, 1, 2, 1, 1)  # L2-nearest: code 1; smallest angle: code 0
    _, index = quantizer.quantize(vector)
    assert int(index) == 0
    l2 = MultiScaleQuantizer(1, 2, 2, ((1, 1),), beta=0.25)
    with torch.no_grad():
        l2.codebooks.copy_(quantizer.codebooks)
    assert int(l2.quantize(vector)[1]) == 1


def test_carp_phi_is_half_identity_half_conv_after_bicubic_upsampling():
    quantizer = carp()[0].tokenizer.quantizer
    codes = torch.randn(3, 4, quantizer.channels, 1, 2)
    length = quantizer.scales[-1][1]
    up = F.interpolate(codes.flatten(0, 1), size=(1, length), mode="bicubic", align_corners=False).reshape(3, -1, 1,
                                                                                                           length)
    expected = 0.5 * up + 0.5 * quantizer.refiners[1](up)
    torch.testing.assert_close(quantizer.refine(1, codes, (1, length)), expected.view(3, 4, -1, 1, length))


def test_h3dp_quantiser_is_unchanged_l2_bilinear_and_the_conv_alone():
    policy, _ = build("h3dp")
    quantizer = policy.quantizer
    assert (quantizer.similarity, quantizer.upsample, quantizer.phi_ratio) == ("l2", "bilinear", 1.0)
    codes = torch.randn(2, quantizer.layers, quantizer.channels, 3, 3)
    up = F.interpolate(codes.flatten(0, 1), size=(7, 7), mode="bilinear", align_corners=False).reshape(2, -1, 7, 7)
    expected = quantizer.refiners[2](up).view(2, quantizer.layers, -1, 7, 7)
    assert torch.equal(quantizer.refine(2, codes, (7, 7)), expected)


def test_carp_vq_loss_averages_the_scales():
    tokenizer = carp()[0].tokenizer
    twin = copy.deepcopy(tokenizer)  # training steps seed and restart codes: compare from one state
    chunks = torch.rand(8, 4, 4) * 2 - 1
    torch.manual_seed(0)
    reconstruction, loss, _ = tokenizer(chunks)
    torch.manual_seed(0)
    consistency = twin.quantizer(twin._latent(chunks)).consistency
    expected = F.mse_loss(reconstruction, chunks) + consistency / len(tokenizer.quantizer.scales)
    torch.testing.assert_close(loss, expected)


def test_carp_joint_tokenizer_keeps_the_earlier_layout():
    policy, _ = carp(tokenizer="joint", code_similarity="l2", upsample="bilinear", phi_ratio=1.0)
    tokens = policy.tokenizer.tokenize(torch.rand(5, 4, 4) * 2 - 1)
    assert policy.tokenizer.groups == 1 and [t.shape[1] for t in tokens] == list(policy.config.scales)
    with pytest.raises(HarnessError, match="tokenizer must be per_dimension or joint"):
        carp(tokenizer="shared")
