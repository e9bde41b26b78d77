"""Noise schedules and the reverse process, through diffusers' schedulers.

The paper's schedule (Appendix A, alpha_t = f(t)/f(0) with f(t) = cos^2(pi/2 (t/T + s)/(1 + s))) is
diffusers' ``squaredcos_cap_v2`` (Nichol & Dhariwal's cosine schedule, betas capped at 0.999).
DDIM with eta = 0 is the paper's sigma_t = 0 ODE; DDPM is its VP-SDE sampler.

The reverse process runs from a^T to a^0 (Section 3.3). diffusers indexes timesteps 0..T-1, its
index i being the paper's t = i + 1, and its default "leading" spacing starts below T-1 (T = 50 with
20 steps visits 38, 36, .., 0: the first step already sees a partly denoised chunk, though sampling
starts from pure noise). We visit n timesteps evenly spaced from T-1 down to 0 ("linspace"): the
first step sees the pure noise a^T, the last one, at t = 0, lands on a^0 (alpha = 1), and every stage
of H3DP's hierarchical generation gets its share of the n steps, the finest stage the last one.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class DiffusionConfig:
    train_timesteps: int = 50  # T
    inference_timesteps: int = 20
    sampler: str = "ddim"  # ddim (sigma_t = 0) | ddpm
    prediction_type: str = "epsilon"  # epsilon | sample
    beta_schedule: str = "squaredcos_cap_v2"
    clip_sample: bool = True
    # linspace (n steps from T-1 to 0) | trailing (T-1 first, then every T/n down to T/n - 1, whose step
    # lands on a^0) | leading (diffusers' default, what Diffusion Policy's and DP3's code run: starts
    # at T - T/n, e.g. 38 of 0..49)
    timestep_spacing: str = "linspace"

    def __post_init__(self):
        if self.sampler not in ("ddim", "ddpm"):
            raise ValueError(f"sampler must be ddim or ddpm, got {self.sampler!r}")
        if self.timestep_spacing not in ("trailing", "linspace", "leading"):
            raise ValueError(f"timestep_spacing must be trailing, linspace or leading, got {self.timestep_spacing!r}")
        if self.prediction_type not in ("epsilon", "sample"):
            raise ValueError(f"prediction_type must be epsilon or sample, got {self.prediction_type!r}")
        if not 1 <= self.inference_timesteps <= self.train_timesteps:
            raise ValueError("need 1 <= inference_timesteps <= train_timesteps")


def make_scheduler(config: DiffusionConfig):
    from diffusers import DDPMScheduler

    common = dict(num_train_timesteps=config.train_timesteps, beta_schedule=config.beta_schedule,
                  clip_sample=config.clip_sample, prediction_type=config.prediction_type,
                  timestep_spacing=config.timestep_spacing)
    if config.sampler == "ddim":
        return _grid_ddim_scheduler_class()(**common, set_alpha_to_one=True, steps_offset=0)
    # DDPM already steps to the next timestep of its grid (DDPMScheduler.previous_timestep).
    return DDPMScheduler(**common, variance_type="fixed_small")


@functools.cache  # diffusers loads in ~1.5 s: imported on first use, the class built once
def _grid_ddim_scheduler_class():
    from diffusers import DDIMScheduler
    from diffusers.schedulers.scheduling_ddim import DDIMSchedulerOutput

    class GridDDIMScheduler(DDIMScheduler):
        """diffusers' DDIM with sigma_t = 0, stepping from each visited timestep to the next one visited.

        diffusers steps from t to t - T // n, the next visited timestep only on an evenly spaced grid;
        a grid from T-1 to 0 is rarely even (T = 50, n = 20: steps of 2 and 3), and stepping to a
        timestep the sampler never visits would hand the next step a chunk at the wrong noise level.
        The update is diffusers' own for eta = 0 (x_0 clipped when clip_sample, epsilon kept as
        predicted), with the previous timestep read from the grid; after the last one alpha = 1 (a^0).
        """

        def step(self, model_output: torch.Tensor, timestep, sample: torch.Tensor,
                 generator: torch.Generator | None = None) -> DDIMSchedulerOutput:
            t = int(timestep)
            later = self.timesteps[self.timesteps < t]  # the grid descends
            alpha = self.alphas_cumprod[t]
            alpha_prev = self.alphas_cumprod[int(later[0])] if len(later) else self.final_alpha_cumprod
            if self.config.prediction_type == "epsilon":
                epsilon = model_output
                original = (sample - (1 - alpha).sqrt() * epsilon) / alpha.sqrt()
            else:
                original = model_output
                epsilon = (sample - alpha.sqrt() * original) / (1 - alpha).sqrt()
            if self.config.clip_sample:
                original = original.clamp(-self.config.clip_sample_range, self.config.clip_sample_range)
            prev_sample = alpha_prev.sqrt() * original + (1 - alpha_prev).sqrt() * epsilon
            return DDIMSchedulerOutput(prev_sample=prev_sample, pred_original_sample=original)

    return GridDDIMScheduler


def diffusion_loss(denoiser: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], actions: torch.Tensor,
                   scheduler, prediction_type: str) -> torch.Tensor:
    """Eq. (5) with gamma_t = 1: noise the clean chunk at a uniform random t, regress the target."""
    noise = torch.randn_like(actions)
    steps = torch.randint(0, scheduler.config.num_train_timesteps, (actions.shape[0],), device=actions.device)
    noisy = scheduler.add_noise(actions, noise, steps)
    target = noise if prediction_type == "epsilon" else actions
    prediction = denoiser(noisy, steps)
    errors = _denoising_errors.get()
    if errors is not None:
        errors.append((steps.detach(), (prediction.detach() - target).pow(2).flatten(1).mean(1)))
    # The training loss itself stays F.mse_loss: a per-sample mean first would round differently.
    return torch.nn.functional.mse_loss(prediction, target)


_denoising_errors: contextvars.ContextVar[list | None] = contextvars.ContextVar("denoising_errors", default=None)


@contextlib.contextmanager
def record_denoising_errors() -> Iterator[list[tuple[torch.Tensor, torch.Tensor]]]:
    """Inside the block, every `diffusion_loss` appends (timesteps (B,), per-sample squared error (B,)):
    what the vision-reliance probe compares between true and shuffled observations, by stage."""
    errors: list[tuple[torch.Tensor, torch.Tensor]] = []
    token = _denoising_errors.set(errors)
    try:
        yield errors
    finally:
        _denoising_errors.reset(token)


# Analyses (e.g. `harness analyze spectrum`) read the intermediate chunks of the reverse process
# without every policy threading a callback through its predict_action.
_trajectory: contextvars.ContextVar[list | None] = contextvars.ContextVar("trajectory", default=None)


@contextlib.contextmanager
def record_trajectory() -> Iterator[list[tuple[int, torch.Tensor]]]:
    """Inside the block, `sample` appends (t, a_t) for the input of every denoising step (the first is
    the initial Gaussian noise) and (-1, a) for the final output, in normalised action units."""
    steps: list[tuple[int, torch.Tensor]] = []
    token = _trajectory.set(steps)
    try:
        yield steps
    finally:
        _trajectory.reset(token)


# A batched evaluation (episodes in lockstep) hands each batch row its episode's own generator, so an
# episode draws the same noise beside any batch-mates as it does alone, without an argument threaded
# through every policy's predict_action.
_row_generators: contextvars.ContextVar[list | None] = contextvars.ContextVar("row_generators", default=None)


@contextlib.contextmanager
def noise_per_row(generators: list[torch.Generator]) -> Iterator[None]:
    """Inside the block, `sample` draws batch row i's noise from generators[i] (the batch must have
    len(generators) rows): the initial a^T and, for DDPM, every step's noise."""
    token = _row_generators.set(list(generators))
    try:
        yield
    finally:
        _row_generators.reset(token)


@torch.no_grad()
def sample(denoiser: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], shape: tuple[int, ...], scheduler,
           inference_timesteps: int, generator: torch.Generator | None = None,
           device: torch.device | str = "cpu") -> torch.Tensor:
    """Run the reverse process from Gaussian noise. `denoiser(a_t, t)` may condition on t (H3DP does).
    Noise comes from `generator`, else from the rows' generators of `noise_per_row`, else from torch's."""
    from diffusers.utils.torch_utils import randn_tensor

    rows = _row_generators.get()
    if generator is None and rows is not None:
        if len(rows) != shape[0]:
            raise ValueError(f"noise_per_row holds {len(rows)} generators for a batch of {shape[0]}")
        generator = rows  # diffusers draws row i from generator[i] (randn_tensor, DDPMScheduler.step)
    # A single generator or none: torch.randn(shape) itself; a list: each row from its own generator.
    actions = randn_tensor(shape, generator=generator, device=torch.device(device))
    scheduler.set_timesteps(inference_timesteps)
    trajectory = _trajectory.get()
    for t in scheduler.timesteps:
        if trajectory is not None:
            trajectory.append((int(t), actions.clone()))
        steps = torch.full((shape[0],), int(t), device=device, dtype=torch.long)
        prediction = denoiser(actions, steps)
        extra = {"generator": generator} if generator is not None else {}
        actions = scheduler.step(prediction, t, actions, **extra).prev_sample
    if trajectory is not None:
        trajectory.append((-1, actions.clone()))
    return actions
