"""Budgets: the paper's Appendix A tables are encoded exactly; bad budgets fail clearly."""

import pytest

from harness.budgets import WindowSpec, base_policy, resolve
from harness.errors import HarnessError

# (suite, T_o, T_a, T_p, betas, lr, weight decay, LR schedule, T, inference steps, sampler, image size)
APPENDIX_A = [
    ("metaworld", 2, 2, 4, (0.95, 0.999), 1e-4, 1e-6, "cosine", 50, 20, "ddim", (128, 128)),
    ("adroit", 2, 2, 4, (0.95, 0.999), 1e-4, 1e-6, "cosine", 50, 20, "ddim", (84, 84)),
    ("maniskill", 2, 8, 16, (0.9, 0.95), 1e-4, 1e-4, "one_cycle", 100, 100, "ddpm", (128, 128)),
    ("robotwin", 3, 2, 8, (0.95, 0.999), 1e-4, 1e-6, "cosine", 100, 100, "ddpm", (180, 320)),
]


@pytest.mark.parametrize("row", APPENDIX_A, ids=[r[0] for r in APPENDIX_A])
def test_paper_budget_matches_appendix_a(row):
    suite, t_o, t_a, t_p, betas, lr, wd, schedule, steps, inference, sampler, size = row
    config = resolve("paper", suite, "h3dp")
    assert config.horizons == WindowSpec(t_o, t_a, t_p)
    assert tuple(config.train.betas) == betas and config.train.lr == lr and config.train.weight_decay == wd
    assert config.train.lr_schedule == schedule
    assert config.diffusion == {"train_timesteps": steps, "inference_timesteps": inference, "sampler": sampler,
                                "prediction_type": "epsilon"}
    assert tuple(config.image_size) == size
    assert config.policy_options["stage_boundaries"] == [0.0, 0.4, 0.6, 0.8, 1.0]
    assert config.eval.episodes == 20 and config.train.eval_every_epochs == 200


def test_paper_scales_and_layers_per_benchmark_and_group():
    assert resolve("paper", "metaworld", "h3dp", "medium").policy_options["scales"] == [[1, 1], [3, 3], [5, 5], [7, 7]]
    assert resolve("paper", "adroit", "h3dp").policy_options["scales"][-1] == [6, 6]
    assert resolve("paper", "robotwin", "h3dp").policy_options["scales"] == [[1, 3], [3, 5], [5, 7], [5, 9]]
    layers = {g: resolve("paper", "metaworld", "h3dp", g).policy_options["n_layers"]
              for g in ("medium", "hard", "hard++")}
    assert layers == {"medium": 3, "hard": 4, "hard++": 4}
    assert resolve("paper", "adroit", "h3dp").policy_options["n_layers"] == 4
    assert resolve("paper", "maniskill", "h3dp").policy_options["n_layers"] == 3


def test_variants_override_their_base_policy():
    config = resolve("cpu", "metaworld", "h3dp-layering-only")
    assert base_policy("h3dp-layering-only") == "h3dp" and base_policy("dp") == "dp"
    assert config.policy == "h3dp-layering-only"
    assert config.policy_options["multiscale"] is False and config.policy_options["hierarchical_action"] is False
    assert config.policy_options["encoder_widths"] == resolve("cpu", "metaworld", "h3dp").policy_options[
        "encoder_widths"]


@pytest.mark.parametrize(("masked_budget", "base"), [("cpu_pmask", "cpu"), ("paper_pmask", "paper")])
def test_pmask_budgets_mask_every_image_method_alike_and_not_the_blind_control(masked_budget, base):
    """`cpu_pmask` and `paper_pmask` are `cpu` and `paper` with p-masking (Appendix D.3) for DP, DP
    (w/ depth) and H3DP, its variants included; the blind control keeps its proprioception (a budget's
    options for a variant name go on top of the variant's); nothing else differs from the base."""
    from harness.budgets import budget_resources

    for policy in ("dp", "dp_depth", "h3dp", "h3dp-no-hierarchical", "dp-blind", "dp3", "dp_dinov2", "carp"):
        masked, plain = resolve(masked_budget, "metaworld", policy), resolve(base, "metaworld", policy)
        expected = {"dp-blind": False, "dp3": None, "dp_dinov2": None, "carp": None}.get(policy, True)
        assert masked.policy_options.get("proprio_mask") == expected, policy
        others = {k: v for k, v in masked.policy_options.items() if k != "proprio_mask"}
        assert others == plain.policy_options and masked.train == plain.train and masked.eval == plain.eval
        assert masked.vision_probe == plain.vision_probe and masked.image_size == plain.image_size
        assert masked.budget == masked_budget and masked.hash() != plain.hash()
    assert resolve(masked_budget, "adroit", "h3dp").policy_options["n_layers"] == 4  # the suite's still applies
    assert budget_resources(masked_budget) == budget_resources(base)  # a paper-length job asks for its GPU


def test_cpu_pmask_x3_is_cpu_pmask_three_times_as_long_in_every_suite():
    """The same models, masks and evaluations as `cpu_pmask`, 3x the epochs (10 evaluations still) and
    the vision probe every 5 epochs."""
    import dataclasses

    for suite in ("metaworld", "maniskill", "robosuite", "adroit"):
        for policy in ("dp", "h3dp", "dp-blind"):
            longer, short = resolve("cpu_pmask_x3", suite, policy), resolve("cpu_pmask", suite, policy)
            assert longer.train.epochs == 3 * short.train.epochs, suite
            assert longer.train.epochs // longer.train.eval_every_epochs == 10, suite
            assert longer.policy_options == short.policy_options and longer.eval == short.eval
            assert longer.vision_probe.every_epochs == 5
            unchanged = ("epochs", "eval_every_epochs", "checkpoint_every_epochs")
            assert {k: v for k, v in dataclasses.asdict(longer.train).items() if k not in unchanged} == \
                   {k: v for k, v in dataclasses.asdict(short.train).items() if k not in unchanged}


def test_config_hash_is_stable_and_sensitive():
    assert resolve("cpu", "metaworld", "dp").hash() == resolve("cpu", "metaworld", "dp").hash()
    assert resolve("cpu", "metaworld", "dp").hash() != resolve("cpu", "metaworld", "dp_depth").hash()


def test_eval_settings_added_later_keep_earlier_records_hashes_at_their_default():
    """The committed cpu records (results/runs) were hashed before eval.batch, eval.overlap and the
    vision probe existed; at their defaults (1, off) they stay out of the hash, and so does an absent
    probe; any other value is in it (the cpu budget now probes and batches, so its runs hash anew)."""
    import dataclasses

    probed = resolve("cpu", "metaworld", "dp")
    assert probed.eval.batch == 10 and probed.eval.overlap  # the cpu budget's speed levers (issue 34)
    config = dataclasses.replace(probed, vision_probe=None, eval=dataclasses.replace(probed.eval, batch=1,
                                                                                       overlap=False))
    assert "batch" not in config.to_dict()["eval"] and "overlap" not in config.to_dict()["eval"]
    assert config.hash() == "3fab49017dea252c"  # results/runs/metaworld/button-press-topdown/dp/cpu/seed_0
    assert probed.hash() != config.hash() and probed.to_dict()["vision_probe"]["demo_seed"] == 9999
    batched = dataclasses.replace(config, eval=dataclasses.replace(config.eval, batch=10))
    assert batched.to_dict()["eval"]["batch"] == 10 and batched.hash() != config.hash()
    assert resolve("quick", "smoke", "dp").eval.batch == 10


def assert_budget_refused(path, text: str, match: str) -> None:
    """A budget file of `text` at `path` is one HarnessError matching `match` when resolved."""
    path.write_text(text)
    with pytest.raises(HarnessError, match=match):
        resolve(str(path), "metaworld", "dp")


def test_bad_budgets(tmp_path):
    with pytest.raises(HarnessError, match="unknown budget"):
        resolve("nope", "metaworld", "dp")
    bad = tmp_path / "b.yaml"
    assert_budget_refused(bad, "name: b\ndefaults: {demos: 3}\n", "missing section|missing key")
    assert_budget_refused(bad, "name: b\ndefaults: [\n", "invalid YAML")
    with pytest.raises(HarnessError, match="does not exist"):
        resolve(str(tmp_path / "missing.yaml"), "metaworld", "dp")


def test_a_budget_extends_another_key_by_key(tmp_path):
    """`long` is `cpu` with its epochs, evaluation and probe cadence replaced; everything else is cpu's
    (models, data, evaluation protocol). A budget file may extend a packaged budget or a file beside it;
    a loop of extends and a non-name are one error each."""
    cpu, long = resolve("cpu", "metaworld", "h3dp"), resolve("long", "metaworld", "h3dp")
    assert (long.budget, long.train.epochs, long.train.eval_every_epochs) == ("long", 500, 50)
    assert long.vision_probe.every_epochs == 10 and long.vision_probe.windows == cpu.vision_probe.windows
    assert long.policy_options == cpu.policy_options and long.eval == cpu.eval and long.demos == cpu.demos
    assert resolve("long", "maniskill", "dp").horizons == resolve("cpu", "maniskill", "dp").horizons
    base = tmp_path / "base.yaml"
    base.write_text("name: base\nextends: cpu\ndefaults: {demos: 7}\n")
    child = tmp_path / "child.yaml"
    child.write_text("name: child\nextends: base.yaml\ndefaults: {train: {epochs: 3}}\n")
    config = resolve(str(child), "metaworld", "dp")
    assert (config.budget, config.demos, config.train.epochs, config.train.lr) == ("child", 7, 3, cpu.train.lr)
    base.write_text("name: base\nextends: child.yaml\n")
    with pytest.raises(HarnessError, match="extends it back"):
        resolve(str(child), "metaworld", "dp")
    assert_budget_refused(child, "name: child\nextends: [cpu]\n", "extends should name a budget")
