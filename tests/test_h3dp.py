"""H3DP maths pinned: layering (Eq. 1), partition, quantisation (Eq. 2), the residual multi-scale
loop (Algorithm 1), stage assignment (Section 3.3), gradient flow, and learning on a fixed batch."""

import dataclasses

import numpy as np
import pytest
from helpers import assert_learns_on_fixed_batch, policy_context_for_tests, require_torch_extra

torch = require_torch_extra()

from harness.budgets import resolve  # noqa: E402
from harness.policy_factory import build_policy  # noqa: E402
from policies.common.multiscale_vq import MultiScaleQuantizer  # noqa: E402
from policies.h3dp.configuration_h3dp import H3DPConfig  # noqa: E402
from policies.h3dp.layering import depth_layer_index, gmm_layer_index, gmm_layer_table, lid_boundaries, partition  # noqa: E402
from policies.h3dp.modeling_h3dp import stage_index  # noqa: E402


def test_lid_boundaries_for_three_layers():
    np.testing.assert_allclose(lid_boundaries(3), [0.1, 0.3, 0.6])
    depth = torch.tensor([0.0001, 0.0999, 0.1, 0.1001, 0.2999, 0.3, 0.3001, 0.5999, 0.6, 0.6001, 0.99, 1.0],
                         dtype=torch.float64)
    got = depth_layer_index(depth, 3, 0.0, 1.0, eps=0.0).tolist()
    assert got == [0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3, 3]


def test_lid_in_metres_out_of_range_and_invalid_depth():
    d_min, d_max = 1.4, 2.6
    depth = torch.tensor([1.0, 1.45, 1.6, 1.9, 2.3, 3.5, 0.0])
    assert depth_layer_index(depth, 3, d_min, d_max).tolist() == [0, 0, 1, 2, 3, 3, 3]
    # Linear-increasing bins: for N=4 the boundaries are m(m+1)/30.
    np.testing.assert_allclose(lid_boundaries(4), [2 / 30, 6 / 30, 12 / 30, 20 / 30])


def test_masks_partition_the_image():
    torch.manual_seed(0)
    rgbd = torch.rand(2, 4, 8, 8) + 0.1
    depth = torch.rand(2, 8, 8) * 2
    depth[0, 0, :4] = 0.0  # no return
    index = depth_layer_index(depth, 3, 0.2, 1.8)
    layers = partition(rgbd, index, 3)
    assert layers.shape == (2, 4, 4, 8, 8)
    torch.testing.assert_close(layers.sum(1), rgbd)  # every pixel in exactly one layer
    occupied = (layers.abs().sum(2) > 0).long()
    assert (occupied.sum(1) == 1).all()
    assert (occupied[0, 3, 0, :4] == 1).all()  # invalid depth -> far layer N


def test_gmm_layering_orders_components_by_depth():
    rng = np.random.default_rng(0)
    sample = np.concatenate([rng.normal(1.5, 0.02, 5000), rng.normal(1.9, 0.02, 5000), rng.normal(2.4, 0.05, 5000)])
    table = torch.from_numpy(gmm_layer_table(sample, 2, 1.4, 2.6))
    index = gmm_layer_index(torch.tensor([1.5, 1.9, 2.4, 0.0]), table, 1.4, 2.6)
    assert index.tolist() == [0, 1, 2, 2]


def test_quantisation_picks_the_l2_nearest_code():
    torch.manual_seed(0)
    quantizer = MultiScaleQuantizer(2, 8, 16, ((3, 3),), beta=0.25)
    x = torch.randn(3, 2, 8, 3, 3)
    codes, index = quantizer.quantize(x)
    for m in range(2):
        vectors = x[:, m].permute(0, 2, 3, 1).reshape(-1, 8)
        brute = ((vectors[:, None] - quantizer.codebooks[m][None]) ** 2).sum(-1).argmin(-1)
        assert torch.equal(index[:, m].reshape(-1), brute)
        torch.testing.assert_close(codes[:, m].permute(0, 2, 3, 1).reshape(-1, 8), quantizer.codebooks[m][brute])


def test_residual_loop_reconstructs_features_as_scales_grow():
    torch.manual_seed(0)
    scales = ((1, 1), (3, 3), (5, 5), (7, 7))
    quantizer = MultiScaleQuantizer(2, 8, 64, scales, beta=0.25)
    # Smooth features (coarse structure plus detail), as a conv encoder produces.
    base = torch.randn(16, 2, 8, 1, 1) + 0.5 * torch.nn.functional.interpolate(
        torch.randn(32, 8, 3, 3), size=(7, 7), mode="bilinear").view(16, 2, 8, 7, 7)
    features = base + 0.1 * torch.randn(16, 2, 8, 7, 7)
    optimizer = torch.optim.Adam(quantizer.parameters(), lr=1e-2)
    for _ in range(150):
        loss = quantizer(features).consistency
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        outputs, _, usage, _ = quantizer(features)
    errors = [float(((f_hat - features) ** 2).mean() / (features ** 2).mean()) for f_hat in outputs]
    assert all(a > b for a, b in zip(errors, errors[1:], strict=False)), errors
    assert errors[-1] < 0.5 * errors[0], errors
    assert usage["perplexity_scale4"] > 1.0


def test_without_vector_quantisation_the_features_follow_the_encoder_continuously():
    """`vector_quantize=False` (the ablation of Eq. 2): no codebook lookup, so f̂_K moves with every
    change of f, where the quantised f̂_K holds still until a code flips; the refiners still learn
    from L_consistency."""
    torch.manual_seed(0)
    scales = ((1, 1), (3, 3), (7, 7))
    features = torch.randn(4, 2, 8, 7, 7)
    nudge = 1e-3 * torch.randn_like(features)
    quantised = MultiScaleQuantizer(2, 8, 16, scales, beta=0.25).eval()
    continuous = MultiScaleQuantizer(2, 8, 16, scales, beta=0.25, quantize=False).eval()
    with torch.no_grad():
        still = quantised(features).features[-1] - quantised(features + nudge).features[-1]
        moved = continuous(features).features[-1] - continuous(features + nudge).features[-1]
    assert float(still.abs().max()) < 1e-6  # float rounding of f + f̂ - f
    assert float(moved.abs().max()) > 1e-4
    continuous.train()
    out = continuous(features)
    assert out.indices == [] and out.usage == {}
    out.consistency.backward()
    assert all(r.weight.grad is not None and float(r.weight.grad.abs().sum()) > 0 for r in continuous.refiners)


def test_stage_of_every_timestep_matches_the_boundaries():
    steps = torch.arange(50)  # diffusers' 0-based timesteps; paper t = step + 1
    stage = stage_index(steps, 50, (0.0, 0.4, 0.6, 0.8, 1.0)).tolist()
    for step, k in zip(range(50), stage, strict=True):
        t = step + 1
        expected = 0 if t > 30 else 1 if t > 20 else 2 if t > 10 else 3
        assert k == expected, (t, k)
    # With 20 DDIM steps over T=50 the coarse-to-fine schedule visits every stage, coarsest first.
    from policies.common.diffusion import DiffusionConfig, make_scheduler

    scheduler = make_scheduler(DiffusionConfig(train_timesteps=50, inference_timesteps=20))
    scheduler.set_timesteps(20)
    visited = stage_index(scheduler.timesteps, 50, (0.0, 0.4, 0.6, 0.8, 1.0)).tolist()
    assert visited == sorted(visited) and set(visited) == {0, 1, 2, 3}


def make_policy(**options):
    config = resolve("smoke", "metaworld", "h3dp")
    config = dataclasses.replace(config, policy_options={**config.policy_options, **options})
    torch.manual_seed(0)
    policy = build_policy(config, policy_context_for_tests(config, (1.4, 2.6)))
    policy.fit_normalizer({"action": {"min": -np.ones(4), "max": np.ones(4)},
                           "proprio": {"min": -np.ones(4), "max": np.ones(4)},
                           "depth": {"sample": np.random.default_rng(0).uniform(1.4, 2.6, 5000)}})
    h, w = config.image_size
    batch = {"rgb": torch.randint(0, 255, (8, 2, h, w, 3), dtype=torch.uint8),
             "depth": 1.4 + 1.2 * torch.rand(8, 2, h, w), "proprio": torch.randn(8, 2, 4),
             "action": torch.rand(8, 4, 4) * 2 - 1}
    return policy, batch


def test_diffusion_gradient_reaches_the_encoders_through_the_final_scale():
    policy, batch = make_policy(alpha=0.0)  # no consistency loss: only the diffusion path remains
    loss, _ = policy.compute_loss(batch)
    loss.backward()
    for name, parameter in policy.encoder.named_parameters():
        assert parameter.grad is not None and parameter.grad.abs().sum() > 0, name
    refiner = policy.quantizer.refiners[-1].weight
    assert refiner.grad is not None and refiner.grad.abs().sum() > 0


def test_the_encoders_channels_last_layout_changes_no_feature_and_no_gradient():
    # The layout is a speed choice (bench/grouped_conv_layout.py): the same convolutions in NCHW give
    # the same features and weight gradients, to float rounding.
    policy, batch = make_policy()
    layers = policy.layer_images(batch["rgb"].flatten(0, 1).permute(0, 3, 1, 2).float() / 255.0,
                                 batch["depth"].flatten(0, 1))
    results, first_inputs = {}, []
    first = policy.encoder.net[0].register_forward_hook(lambda module, inputs, output: first_inputs.append(inputs[0]))
    for layout in (torch.channels_last, torch.contiguous_format):
        policy.encoder.memory_format = layout
        policy.encoder.zero_grad()
        features = policy.encoder(layers)
        (features * torch.linspace(-1, 1, features.numel()).view_as(features)).sum().backward()
        results[layout] = features.detach(), [p.grad.clone() for p in policy.encoder.parameters()]
    first.remove()
    assert [x.is_contiguous(memory_format=torch.channels_last) for x in first_inputs] == [True, False]
    (nhwc, nhwc_grads), (nchw, nchw_grads) = results.values()
    assert nhwc.is_contiguous() and nhwc.shape == nchw.shape
    torch.testing.assert_close(nhwc, nchw, rtol=1e-4, atol=1e-5)
    for a, b in zip(nhwc_grads, nchw_grads, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-4 * float(b.abs().max()))  # summed over the batch


def test_consistency_loss_trains_codebooks():
    policy, batch = make_policy()
    _, consistency, _ = policy.encode(batch)
    consistency.backward()
    assert policy.quantizer.codebooks.grad.abs().sum() > 0


def test_inference_conditions_each_stage_on_its_scale():
    policy, batch = make_policy()
    policy.eval()
    obs = {k: v[:1] for k, v in batch.items() if k != "action"}
    conds, _, _ = policy.encode(obs)
    seen = []
    unet_forward = policy.unet.forward

    def recording_forward(actions, steps, cond):
        seen.append(next(k for k, c in enumerate(conds) if torch.equal(c, cond)))
        return unet_forward(actions, steps, cond)

    policy.unet.forward = recording_forward
    policy.predict_action(obs)
    expected = stage_index(policy.scheduler.timesteps, policy.context.diffusion.train_timesteps,
                           policy.config.stage_boundaries).tolist()
    assert seen == expected and seen[0] == 0 and seen[-1] == len(conds) - 1


@pytest.mark.parametrize("options", [{}, {"layering": "gmm"}, {"layering": "none"}, {"multiscale": False},
                                     {"hierarchical_action": False}, {"n_layers": 1}, {"n_layers": 6},
                                     {"keep_far_layer": True}, {"depth_range": "per_frame"},
                                     {"train_condition": "stage"}, {"proprio_mask": True}])
def test_variants_train_and_act(options):
    policy, batch = make_policy(**options)
    loss, metrics = policy.compute_loss(batch)
    loss.backward()
    assert torch.isfinite(loss) and "consistency_loss" in metrics
    policy.eval()
    actions = policy.predict_action({k: v[:2] for k, v in batch.items() if k != "action"})
    assert actions.shape == (2, 4, 4) and torch.isfinite(actions).all()


def test_a_training_step_reduces_loss_on_a_fixed_batch():
    policy, batch = make_policy()
    assert_learns_on_fixed_batch(policy, batch)


def test_visual_encoder_is_small_at_paper_scale():
    config = resolve("paper", "metaworld", "h3dp", "hard")
    policy = build_policy(config, policy_context_for_tests(config, (1.4, 2.6)))
    assert policy.config.n_layers == 4
    assert policy.visual_parameters() < 700_000  # the paper: "< 0.7M parameters"


def test_bad_options_are_rejected():
    with pytest.raises(ValueError, match="layering"):
        H3DPConfig(layering="kmeans")
    with pytest.raises(ValueError, match="stage_boundaries"):
        H3DPConfig(stage_boundaries=(0.0, 0.5, 1.0))


def test_unused_codes_are_restarted_from_current_features():
    torch.manual_seed(0)
    quantizer = MultiScaleQuantizer(1, 4, 32, ((2, 2),), beta=0.25)
    features = torch.randn(64, 1, 4, 2, 2) * 3 + 10  # far from the initial codebook around 0
    quantizer(features)  # the first training batch seeds every code from the data
    assert bool(quantizer.initialised)
    assert (quantizer.codebooks.detach() - 10).abs().mean() < 5
    with torch.no_grad():
        quantizer.codebooks[0, 1:] = -100.0  # all but one code unreachable
    for _ in range(8):
        usage = quantizer(features).usage
    assert usage["perplexity_scale1"] > 8  # dead codes were restarted onto the features
