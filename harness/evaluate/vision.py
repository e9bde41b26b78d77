"""Vision reliance: does a policy use its visual input at all?

On a fixed set of held-out windows (demonstrations from a seed block disjoint from the training
demos', the same windows for every method of a comparison), the policy's own training loss is
computed twice with the same diffusion noise and timesteps: with the true observations, and with
the visual keys (images, depth, point clouds) of every window taken from another window (a
derangement), proprioception and actions kept. Vision reliance = (shuffled - true) / true, its mean
and spread over a few derangements. A policy that acts from proprioception alone scores ~0 however
good its success rate; the blind control scores exactly 0.

For diffusion policies the loss compared is the denoising error alone (per sample, so it can be
split by denoising stage); H3DP's L_consistency is a per-window quantity whose batch mean a shuffle
leaves unchanged. Per stage (H3DP's scales) the loss is the one the reverse process acts on, stage k
conditioned on f̂_k (`Policy.staged_loss`), split by the sampled timestep's stage. Policies without
a diffusion loss (CARP) compare their reported training loss. Beside it, the visual features' spread
across the held-out frames: a collapsed encoder gives the same vector for every frame.

Measuring changes nothing in training: the policy is probed in eval mode, no gradients, inside a
forked RNG (training's random stream is given back as it was).
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass

import numpy as np

from harness.budgets import VisionProbeConfig, WindowSpec
from harness.data.demo_store import DemoDataset
from harness.data.sampler import WindowSampler
from harness.runs import VisionReliance

# The generator that picks the held-out windows: fixed, so every method and seed is probed on the same ones.
WINDOW_SEED = 20_261_222
# Diffusion noise and timesteps of chunk i of the probe come from torch seed NOISE_SEED + i.
NOISE_SEED = 7_919


@dataclass
class HeldOutWindows:
    """The probe's windows as one batch of tensors (obs keys (N, T_o, ...), action (N, T_p, A))."""

    batch: dict

    @classmethod
    def from_dataset(cls, dataset: DemoDataset, horizons: WindowSpec, obs_keys: tuple[str, ...],
                     config: VisionProbeConfig) -> HeldOutWindows:
        import torch

        sampler = WindowSampler(dataset, horizons, obs_keys)
        rng = np.random.default_rng(WINDOW_SEED)
        chosen = np.sort(rng.choice(len(sampler), size=min(config.windows, len(sampler)), replace=False))
        items = [sampler[int(i)] for i in chosen]
        batch = {key: torch.from_numpy(np.stack([item[key] for item in items])) for key in items[0]}
        return cls(batch)

    def __len__(self) -> int:
        return len(self.batch["action"])


def derangement(n: int, rng: np.random.Generator) -> np.ndarray:
    """A uniformly random cyclic permutation of range(n) (Sattolo's algorithm): no window keeps its own
    visual input."""
    order = np.arange(n)
    for i in range(n - 1, 0, -1):
        j = int(rng.integers(0, i))
        order[i], order[j] = order[j], order[i]
    return order


def _chunk_errors(loss_fn, chunk: dict) -> tuple:
    """Per-sample denoising errors and their timesteps on one chunk, or (the loss, None) for a policy
    without a diffusion loss."""
    from policies.common import diffusion

    with diffusion.record_denoising_errors() as errors:
        loss, _ = loss_fn(chunk)
    if not errors:
        return loss.reshape(1).float(), None
    import torch

    return torch.cat([e for _, e in errors]), torch.cat([s for s, _ in errors])


def in_chunks(batch: dict, batch_size: int, device):
    """The batch (tensors of one length, actions or not) in chunks of `batch_size` windows, on `device`."""
    for first in range(0, len(next(iter(batch.values()))), batch_size):
        yield {key: value[first:first + batch_size].to(device) for key, value in batch.items()}


def denoising_errors(loss_fn, batch: dict, batch_size: int, device="cpu") -> tuple:
    """(per-sample errors, their timesteps or None) over the whole batch, chunk i with noise seed NOISE_SEED + i."""
    import torch

    errors, steps = [], []
    for index, chunk in enumerate(in_chunks(batch, batch_size, device)):
        torch.manual_seed(NOISE_SEED + index)
        e, s = _chunk_errors(loss_fn, chunk)
        errors.append(e.cpu())
        steps.append(None if s is None else s.cpu())
    if any(s is None for s in steps):
        return torch.cat(errors), None
    return torch.cat(errors), torch.cat(steps)


def _feature_spread(policy, batch: dict, batch_size: int, device) -> tuple[float | None, float | None]:
    import torch

    chunks = []
    for chunk in in_chunks(batch, batch_size, device):
        features = policy.visual_features(chunk)
        if features is None:
            return None, None
        chunks.append(features.float().cpu())
    features = torch.cat(chunks)
    std = features.std(0, unbiased=False)
    rms = features.pow(2).mean().sqrt()
    return float(std.mean()), float(std.pow(2).mean().sqrt() / rms) if rms > 0 else 0.0


def _relative_increase(true_errors, shuffled_errors: list) -> tuple[float, float]:
    """Mean and population std over derangements of (shuffled loss - true loss) / true loss."""
    base = float(true_errors.mean())
    values = np.array([(float(s.mean()) - base) / base for s in shuffled_errors])
    return float(values.mean()), float(values.std())


@contextlib.contextmanager
def _in_eval_mode(policy):
    was_training = policy.training
    policy.eval()
    try:
        yield
    finally:
        policy.train(was_training)


def _forked_rng(device):
    """Training's random stream, given back as it was when the probe ends."""
    import torch

    return torch.random.fork_rng(devices=[torch.device(device).index or 0] if str(device).startswith("cuda") else [])


@dataclass(frozen=True)
class Shuffled:
    """The loss with some observation keys taken from other windows, against the true loss."""

    reliance: float  # mean over derangements of (shuffled - true) / true
    reliance_std: float
    loss_true: float
    loss_shuffled: float  # mean over derangements
    reliance_by_stage: tuple[float, ...]  # per denoising stage, where the policy has stages


def shuffle_reliance(policy, windows: HeldOutWindows, config: VisionProbeConfig, key_groups: list[tuple[str, ...]],
                     device="cpu") -> list[Shuffled]:
    """For each group of keys, how much the policy's own loss on `windows` rises when those keys are
    deranged across windows (every other key kept): the true loss once, then the same derangements,
    noise and timesteps for every group; in eval mode, without gradients, inside a forked RNG (the
    policy's mode and training's random stream are given back)."""
    import torch

    rng = np.random.default_rng(WINDOW_SEED + 1)
    batch_size = config.batch_size
    orders = [torch.from_numpy(derangement(len(windows), rng)) for _ in range(config.shuffles)]
    results = []
    with _in_eval_mode(policy), torch.no_grad(), _forked_rng(device):
        true_errors, steps = denoising_errors(policy.compute_loss, windows.batch, batch_size, device)
        stage = policy.denoising_stage(steps) if steps is not None else None
        if stage is not None:
            staged_true, _ = denoising_errors(policy.staged_loss, windows.batch, batch_size, device)
        for keys in key_groups:
            deranged = [{key: value[order] if key in keys else value for key, value in windows.batch.items()}
                        for order in orders]
            shuffled = [denoising_errors(policy.compute_loss, batch, batch_size, device)[0] for batch in deranged]
            by_stage: tuple[float, ...] = ()
            if stage is not None:
                staged = [denoising_errors(policy.staged_loss, batch, batch_size, device)[0] for batch in deranged]
                by_stage = tuple(_relative_increase(staged_true[stage == k], [s[stage == k] for s in staged])[0]
                                 for k in range(int(stage.max()) + 1))
            reliance, reliance_std = _relative_increase(true_errors, shuffled)
            results.append(Shuffled(reliance, reliance_std, float(true_errors.mean()),
                                    float(np.mean([float(s.mean()) for s in shuffled])), by_stage))
    return results


def measure(policy, windows: HeldOutWindows, config: VisionProbeConfig, epoch: int, step: int,
            device="cpu") -> VisionReliance:
    """Vision reliance of `policy` (its current weights) on `windows`; see the module docstring."""
    import torch

    started, cpu_started = time.perf_counter(), time.process_time()
    shuffled, = shuffle_reliance(policy, windows, config, [policy.visual_keys], device)
    with _in_eval_mode(policy), torch.no_grad(), _forked_rng(device):
        feature_std, relative_std = _feature_spread(policy, windows.batch, config.batch_size, device)
    return VisionReliance(epoch=epoch, step=step, reliance=shuffled.reliance, reliance_std=shuffled.reliance_std,
                          loss_true=shuffled.loss_true, loss_shuffled=shuffled.loss_shuffled,
                          windows=len(windows), reliance_by_stage=shuffled.reliance_by_stage, feature_std=feature_std,
                          feature_relative_std=relative_std, seconds=time.perf_counter() - started,
                          cpu_seconds=time.process_time() - cpu_started)
