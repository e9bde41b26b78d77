"""Shared policy parts: schedules and samplers against diffusers and the paper's formulas,
normaliser round trip, U-Net shapes, and that DP/DP-depth learn on a fixed batch."""

import math

import numpy as np
import pytest
from helpers import assert_learns_on_fixed_batch, policy_context_for_tests, require_torch_extra

torch = require_torch_extra()

from policies.common.diffusion import DiffusionConfig, make_scheduler, sample  # noqa: E402
from policies.common.normalizer import Normalizer  # noqa: E402
from policies.common.unet1d import ConditionalUnet1D  # noqa: E402
from policies.common.vision import crop, depth_to_unit  # noqa: E402


def test_schedule_is_the_papers_cosine_alpha():
    scheduler = make_scheduler(DiffusionConfig(train_timesteps=50, inference_timesteps=20))
    s, T = 0.008, 50

    def f(t):
        return math.cos(math.pi / 2 * (t / T + s) / (1 + s)) ** 2

    # diffusers indexes steps 0..T-1; its alphas_cumprod[i] is the paper's alpha_{i+1} = f(i+1)/f(0).
    expected = np.array([f(i + 1) / f(0) for i in range(T)])
    capped = expected > 1e-3  # the 0.999 beta cap only touches the very last steps
    np.testing.assert_allclose(scheduler.alphas_cumprod.numpy()[capped], expected[capped], rtol=1e-5)


def test_ddim_step_matches_the_papers_update_with_sigma_zero():
    scheduler = make_scheduler(DiffusionConfig(train_timesteps=50, inference_timesteps=10, clip_sample=False))
    scheduler.set_timesteps(10)
    t, t_prev = int(scheduler.timesteps[3]), int(scheduler.timesteps[4])
    a_t, eps = torch.randn(2, 4, 3), torch.randn(2, 4, 3)
    alpha_t, alpha_prev = scheduler.alphas_cumprod[t], scheduler.alphas_cumprod[t_prev]
    expected = alpha_prev.sqrt() * (a_t - (1 - alpha_t).sqrt() * eps) / alpha_t.sqrt() + (1 - alpha_prev).sqrt() * eps
    got = scheduler.step(eps, t, a_t).prev_sample
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)


def test_ddpm_sigma_is_the_papers_posterior_std():
    config = DiffusionConfig(train_timesteps=50, inference_timesteps=50, sampler="ddpm", clip_sample=False)
    scheduler = make_scheduler(config)
    scheduler.set_timesteps(50)
    t = 30
    alpha_t, alpha_prev = scheduler.alphas_cumprod[t], scheduler.alphas_cumprod[t - 1]
    sigma = ((1 - alpha_prev) / (1 - alpha_t)).sqrt() * (1 - alpha_t / alpha_prev).sqrt()
    torch.testing.assert_close(scheduler._get_variance(t).sqrt(), sigma, rtol=1e-5, atol=1e-7)


def test_sample_loop_equals_a_manual_diffusers_loop():
    config = DiffusionConfig(train_timesteps=50, inference_timesteps=5)
    unet = ConditionalUnet1D(3, 8, (16, 32), step_embed_dim=16)
    cond = torch.randn(2, 8)

    def denoiser(a, t):
        return unet(a, t, cond)

    ours = sample(denoiser, (2, 4, 3), make_scheduler(config), 5, generator=torch.Generator().manual_seed(0))
    reference_scheduler = make_scheduler(config)
    reference_scheduler.set_timesteps(5)
    a = torch.randn((2, 4, 3), generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        for t in reference_scheduler.timesteps:
            a = reference_scheduler.step(unet(a, torch.full((2,), int(t)), cond), t, a).prev_sample
    torch.testing.assert_close(ours, a)


def test_normalizer_round_trip_and_range():
    normalizer = Normalizer({"action": 3})
    low, high = np.array([-1.0, 0.0, 5.0]), np.array([1.0, 2.0, 5.0])  # last dim constant
    normalizer.fit({"action": {"min": low, "max": high}})
    x = torch.tensor([[-1.0, 0.0, 5.0], [1.0, 2.0, 5.0], [0.0, 1.0, 5.0]])
    y = normalizer.normalize("action", x)
    torch.testing.assert_close(y[:2, :2], torch.tensor([[-1.0, -1.0], [1.0, 1.0]]))
    torch.testing.assert_close(normalizer.unnormalize("action", y), x)
    assert torch.isfinite(y).all()


@pytest.mark.parametrize("down_dims, horizon", [((16, 32), 4), ((16, 32, 64), 4), ((16, 32, 64), 16), ((8, 16), 3)])
def test_unet_keeps_the_chunk_shape(down_dims, horizon):
    unet = ConditionalUnet1D(4, 10, down_dims, step_embed_dim=16)
    out = unet(torch.randn(2, horizon, 4), torch.tensor([0, 49]), torch.randn(2, 10))
    assert out.shape == (2, horizon, 4)


def test_random_crop_offsets_per_image_and_centre_crop():
    images = torch.arange(4 * 1 * 6 * 6, dtype=torch.float32).view(4, 1, 6, 6)
    torch.manual_seed(0)
    cropped = crop(images, (4, 4), random=True)
    assert cropped.shape == (4, 1, 4, 4)
    for i in range(4):  # each crop is a contiguous window of its own image
        top, left = divmod(int(cropped[i, 0, 0, 0] - images[i, 0, 0, 0]), 6)
        torch.testing.assert_close(cropped[i, 0], images[i, 0, top:top + 4, left:left + 4])
    torch.testing.assert_close(crop(images, (4, 4), random=False), images[:, :, 1:5, 1:5])


def test_depth_to_unit_maps_no_return_to_far():
    depth = torch.tensor([0.0, 1.0, 1.6, 2.2, 9.0])
    torch.testing.assert_close(depth_to_unit(depth, (1.0, 2.2)), torch.tensor([1.0, 0.0, 0.5, 1.0, 1.0]))


@pytest.mark.parametrize("policy_name", ["dp", "dp_depth"])
def test_training_steps_reduce_loss_on_a_fixed_batch(policy_name):
    from harness.budgets import resolve
    from harness.policy_factory import build_policy

    config = resolve("smoke", "metaworld", policy_name)
    context = policy_context_for_tests(config, (1.0, 2.2))
    torch.manual_seed(0)
    policy = build_policy(config, context)
    policy.fit_normalizer({"action": {"min": -np.ones(4), "max": np.ones(4)},
                           "proprio": {"min": -np.ones(4), "max": np.ones(4)}})
    h, w = config.image_size
    batch = {"rgb": torch.randint(0, 255, (8, 2, h, w, 3), dtype=torch.uint8), "depth": 1 + torch.rand(8, 2, h, w),
             "proprio": torch.randn(8, 2, 4), "action": torch.rand(8, 4, 4) * 2 - 1}
    # 100 steps: at 60 the ratio sat at the 0.8 threshold (0.82 / 0.818 at two seeds), at 100 it is 0.58-0.65.
    assert_learns_on_fixed_batch(policy, batch, steps=100)
    policy.eval()
    actions = policy.predict_action({k: v[:1] for k, v in batch.items() if k != "action"})
    assert actions.shape == (1, 4, 4) and torch.isfinite(actions).all()
    assert policy.obs_keys == (("rgb", "depth", "proprio") if policy_name == "dp_depth" else ("rgb", "proprio"))
