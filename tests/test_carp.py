"""CARP: the action tokenizer reconstructs smooth chunks, token maps have one length per scale, the
transformer is causal across scales, inference decodes what training teaches, and the two training
phases each move only their own parameters under the one trainer."""

import dataclasses

import numpy as np
import pytest
from helpers import assert_learns_on_fixed_batch, policy_context_for_tests, require_torch_extra, write_random_store

torch = require_torch_extra()

from harness.budgets import WindowSpec, resolve  # noqa: E402
from harness.data.sampler import WindowSampler, compute_stats  # noqa: E402
from harness.errors import HarnessError  # noqa: E402
from harness.policy_factory import build_policy  # noqa: E402
from harness.runs import EvalResult, RunDir, RunIdentity  # noqa: E402
from harness.train.trainer import Trainer  # noqa: E402
from policies.carp.configuration_carp import CARPConfig  # noqa: E402
from policies.carp.modeling_carp import ActionTokenizer  # noqa: E402

UNIT_STATS = {"action": {"min": -np.ones(4), "max": np.ones(4)}, "proprio": {"min": -np.ones(4), "max": np.ones(4)}}


def smooth_chunks(n: int, horizon: int, dims: int, seed: int = 0) -> torch.Tensor:
    """Random low-frequency curves in [-1, 1]: what normalised action chunks look like."""
    generator = torch.Generator().manual_seed(seed)
    t = torch.linspace(0, 1, horizon)[None, :, None]
    amplitude = torch.rand(n, 1, dims, generator=generator) * 0.8
    frequency = torch.rand(n, 1, dims, generator=generator) * 1.5
    phase = torch.rand(n, 1, dims, generator=generator) * 6.28
    return amplitude * torch.sin(6.28 * frequency * t + phase)


def make_policy(scales=(1, 2, 3, 4), horizon=4, **options):
    config = resolve("smoke", "metaworld", "carp")
    config = dataclasses.replace(config, horizons=WindowSpec(2, 2, horizon),
                                 policy_options={**config.policy_options, "scales": list(scales), **options})
    torch.manual_seed(0)
    policy = build_policy(config, policy_context_for_tests(config, (1.0, 2.2)))
    policy.fit_normalizer(UNIT_STATS)
    return policy, config


def observation(config, batch: int = 3) -> dict[str, torch.Tensor]:
    h, w = config.image_size
    return {"rgb": torch.randint(0, 255, (batch, 2, h, w, 3), dtype=torch.uint8), "proprio": torch.randn(batch, 2, 4)}


@pytest.mark.slow  # fits the tokenizer
def test_tokenizer_reconstructs_smooth_chunks_after_a_short_fit():
    torch.manual_seed(0)
    tokenizer = ActionTokenizer(4, 8, CARPConfig(scales=(1, 2, 4, 8), latent_dim=16, codebook_size=64,
                                                 tokenizer_width=64))
    chunks = smooth_chunks(512, 8, 4)
    optimizer = torch.optim.Adam(tokenizer.parameters(), lr=2e-3)
    for _ in range(300):
        batch = chunks[torch.randint(0, len(chunks), (64,))]
        _, loss, _ = tokenizer(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    tokenizer.eval()
    held_out = smooth_chunks(128, 8, 4, seed=1)
    with torch.no_grad():
        reconstruction, _, _ = tokenizer(held_out)
    error = float(((reconstruction - held_out) ** 2).mean())
    assert error < 0.15 * float(held_out.var()), (error, float(held_out.var()))  # untrained: ~3x the variance
    # Decoding the token maps alone gives the same reconstruction: the codes carry everything.
    tokens = tokenizer.tokenize(held_out)
    latent = sum(tokenizer.refine(k, index) for k, index in enumerate(tokens))
    torch.testing.assert_close(tokenizer.decode_latent(latent), reconstruction, rtol=1e-4, atol=1e-5)


def test_token_maps_have_one_length_per_scale():
    policy, config = make_policy(scales=(1, 2, 3, 4), tokenizer="joint")  # the per-dimension layout: test_fidelity
    tokens = policy.tokenizer.tokenize(torch.rand(5, 4, 4) * 2 - 1)
    assert [tuple(t.shape) for t in tokens] == [(5, 1), (5, 2), (5, 3), (5, 4)]
    assert all(int(t.max()) < policy.config.codebook_size for t in tokens)
    logits = policy.transformer(policy.encode(observation(config, 5)), policy.scale_inputs(tokens[:-1]))
    assert logits.shape == (5, 10, policy.config.codebook_size)


def test_transformer_is_causal_across_scales():
    policy, config = make_policy(scales=(1, 2, 3, 4), tokenizer="joint")
    policy.eval()
    cond = policy.encode(observation(config, 2))
    inputs = policy.scale_inputs(policy.tokenizer.tokenize(torch.rand(2, 4, 4) * 2 - 1)[:-1])
    base = policy.transformer(cond, inputs)
    changed = [inputs[0], inputs[1] + 5.0, inputs[2]]  # the inputs of scale 3 (f̂_2 resized to l_3)
    other = policy.transformer(cond, changed)
    torch.testing.assert_close(other[:, :3], base[:, :3])  # scales 1 and 2 cannot see scale 3
    assert not torch.allclose(other[:, 3:6], base[:, 3:6])  # scale 3 does
    # A shorter prefix (what inference runs) gives the same logits for the scales it holds.
    torch.testing.assert_close(policy.transformer(cond, inputs[:1]), base[:, :3])


def test_greedy_inference_decodes_what_teacher_forcing_predicts():
    policy, config = make_policy()
    policy.eval()
    obs = observation(config, 3)
    tokens, latent = policy.predict_tokens(obs)
    forced = policy.transformer(policy.encode(obs), policy.scale_inputs(tokens[:-1]))
    assert torch.equal(forced.argmax(-1), torch.cat(tokens, dim=1))
    actions = policy.predict_action(obs)
    assert actions.shape == (3, 4, 4) and torch.isfinite(actions).all()
    policy_topk, _ = make_policy(decoding="top_k", top_k=3)
    policy_topk.eval()
    assert policy_topk.predict_action(obs).shape == (3, 4, 4)


@pytest.mark.parametrize("phase", ["tokenizer", "policy"])
def test_each_phase_learns_on_a_fixed_batch(phase):
    policy, config = make_policy()
    batch = {**observation(config, 8), "action": smooth_chunks(8, 4, 4)}
    policy.set_phase(phase)
    policy.train()
    assert_learns_on_fixed_batch(policy, batch, steps=60)


def test_one_trainer_runs_both_phases_and_each_moves_only_its_parameters(tmp_path):
    config = resolve("smoke", "metaworld", "carp")
    assert [p.name for p in config.train.phases] == ["tokenizer", "policy"]
    assert config.train.epochs == sum(p.epochs for p in config.train.phases)
    dataset = write_random_store(tmp_path / "d.zarr", config.image_size)
    policy = build_policy(config, policy_context_for_tests(config, (1.0, 2.2)))
    policy.fit_normalizer(compute_stats(dataset, ("action", "proprio")))
    snapshots, evaluated = {}, []

    def snapshot(epoch):
        snapshots[epoch] = {k: v.detach().clone() for k, v in policy.state_dict().items()}

    def evaluate(eval_policy, epoch):
        evaluated.append(epoch)
        return EvalResult(0.0)

    train = dataclasses.replace(config.train, batch_size=16)
    snapshot(0)
    trainer = Trainer(policy, WindowSampler(dataset, WindowSpec(2, 2, 4), policy.obs_keys), train,
                      RunDir.of(tmp_path / "runs", RunIdentity("s", "t", "carp", "smoke", 0)), seed=0,
                      evaluate=evaluate, progress=False, on_epoch_end=snapshot)
    state = trainer.fit()
    tokenizer_end = config.train.phases[0].epochs

    def moved(a, b, prefix):
        return any(not torch.equal(snapshots[a][k], snapshots[b][k]) for k in snapshots[a]
                   if k.startswith(prefix) and snapshots[a][k].is_floating_point())

    assert moved(0, tokenizer_end, "tokenizer.") and not moved(0, tokenizer_end, "transformer.")
    assert moved(tokenizer_end, train.epochs, "transformer.") and not moved(tokenizer_end, train.epochs, "tokenizer.")
    assert [row.phase for row in state.train_history] == ["tokenizer"] * tokenizer_end + ["policy"] * (
        train.epochs - tokenizer_end)
    assert all(epoch == 0 or epoch > tokenizer_end for epoch in evaluated)  # no evaluation of a bare tokenizer
    ema = trainer.eval_policy()
    torch.testing.assert_close(ema.tokenizer.quantizer.codebooks, policy.tokenizer.quantizer.codebooks)
    # The copy that is evaluated and probed for vision reliance follows the phase: in the tokenizer's
    # phase its loss never reads an observation, and every probe of the transformer read 0.
    assert ema.phase == "policy" and not ema.tokenizer.training


def test_budget_phases_must_match_the_policys(tmp_path):
    config = resolve("smoke", "metaworld", "carp")
    dataset = write_random_store(tmp_path / "d.zarr", config.image_size, episodes=1)
    policy = build_policy(config, policy_context_for_tests(config, (1.0, 2.2)))
    single = dataclasses.replace(config.train, phases=())
    with pytest.raises(HarnessError, match="trains in phases tokenizer, policy"):
        Trainer(policy, WindowSampler(dataset, WindowSpec(2, 2, 4), policy.obs_keys), single,
                RunDir.of(tmp_path / "runs", RunIdentity("s", "t", "carp", "smoke", 0)), seed=0, progress=False)
    with pytest.raises(HarnessError, match="sum of train.phases"):
        dataclasses.replace(config.train, epochs=99)


def test_resume_inside_the_second_phase_keeps_its_optimiser(tmp_path):
    config = resolve("smoke", "metaworld", "carp")
    dataset = write_random_store(tmp_path / "d.zarr", config.image_size)
    train = dataclasses.replace(config.train, batch_size=16)
    run_dir = RunDir.of(tmp_path / "runs", RunIdentity("s", "t", "carp", "smoke", 0))

    class Crash(Exception):
        pass

    def crash_at(epoch):
        if epoch == 4:  # second epoch of the policy phase
            raise Crash()

    def make(on_epoch_end=None):
        torch.manual_seed(0)
        policy = build_policy(config, policy_context_for_tests(config, (1.0, 2.2)))
        policy.fit_normalizer(compute_stats(dataset, ("action", "proprio")))
        return Trainer(policy, WindowSampler(dataset, WindowSpec(2, 2, 4), policy.obs_keys), train, run_dir, seed=0,
                       progress=False, on_epoch_end=on_epoch_end)

    with pytest.raises(Crash):
        make(crash_at).fit()
    resumed = make()
    assert resumed.load() and resumed.state.epoch == 4 and resumed.policy.phase == "policy"
    saved = torch.load(run_dir.checkpoint, weights_only=False)["optimizer"]
    assert resumed.optimizer.state_dict()["state"].keys() == saved["state"].keys()  # the policy phase's AdamW
    state = resumed.fit()
    assert [row.phase for row in state.train_history][-2:] == ["policy", "policy"]
    assert state.epoch == train.epochs
