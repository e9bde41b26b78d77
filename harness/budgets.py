"""Named budgets (`smoke`, `cpu`, `paper`): plain YAML resolved into typed run configs.

A budget has `defaults`, per-suite overrides (`suites:`), per-policy model options
(`policies:`) and per-policy diffusion and training settings (`policy_diffusion:`,
`policy_train:`). Resolving (budget, suite, policy) gives a `RunConfig`; its JSON form is saved
with every run and its hash is the run's identity.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from harness.devices import PRECISIONS
from harness.errors import HarnessError
from harness.schema import check_keys, check_path_name, from_mapping, load_yaml
from harness.seeding import MAX_SEED

BUDGET_NAMES = ("smoke", "quick", "cpu", "cpu_pmask", "cpu_pmask_x3", "long", "paper", "paper_pmask")


@dataclass(frozen=True)
class WindowSpec:
    """The horizons of Section 3: T_o observations in, T_p actions predicted, T_a of them executed."""

    obs_horizon: int  # T_o
    action_horizon: int  # T_a
    pred_horizon: int  # T_p

    def __post_init__(self):
        if not (1 <= self.obs_horizon <= self.pred_horizon and 1 <= self.action_horizon):
            raise HarnessError(f"bad horizons T_o={self.obs_horizon}, T_a={self.action_horizon}, "
                               f"T_p={self.pred_horizon}: need 1 <= T_o <= T_p and T_a >= 1")
        if self.obs_horizon - 1 + self.action_horizon > self.pred_horizon:
            raise HarnessError(f"T_o - 1 + T_a = {self.obs_horizon - 1 + self.action_horizon} exceeds "
                               f"T_p = {self.pred_horizon}: executed actions must lie in the prediction")

    @classmethod
    def from_budget(cls, horizons: dict[str, int], where: str) -> WindowSpec:
        """A budget's `horizons: {obs, action, pred}` block."""
        if not isinstance(horizons, dict) or set(horizons) != {"obs", "action", "pred"}:
            raise HarnessError(f"{where}: horizons needs exactly obs, action and pred")
        for key, value in horizons.items():
            if isinstance(value, bool) or not isinstance(value, int):
                raise HarnessError(f"{where}: horizons.{key} should be int, got {type(value).__name__} {value!r}")
        return cls(horizons["obs"], horizons["action"], horizons["pred"])

    def to_budget(self) -> dict[str, int]:
        return {"obs": self.obs_horizon, "action": self.action_horizon, "pred": self.pred_horizon}


@dataclass(frozen=True)
class TrainingPhase:
    """One phase of a policy trained in phases (CARP: its tokenizer, then its transformer)."""

    name: str
    epochs: int

    def __post_init__(self):
        _at_least(self, epochs=1)


@dataclass(frozen=True)
class TrainConfig:
    epochs: int
    batch_size: int
    lr: float
    betas: tuple[float, float]
    weight_decay: float
    lr_schedule: str  # cosine | one_cycle | constant
    warmup_steps: int
    grad_clip: float | None  # None: no clipping
    ema: bool
    eval_every_epochs: int
    checkpoint_every_epochs: int
    num_workers: int = 0
    # Evaluate the untrained policy at epoch 0: the learning curve's floor (excluded from top-k).
    eval_untrained: bool = False
    ema_power: float = 0.75
    ema_max_decay: float = 0.9999
    # Policies trained in phases (CARP: tokenizer, then transformer) list them in order, each
    # {name, epochs} in the budget; `epochs` is then their sum. Empty: one phase of `epochs`.
    phases: tuple[TrainingPhase, ...] = ()
    # Autocast precision of the forward pass (fp32 | bf16 | fp16); weights, loss and EMA stay fp32.
    precision: str = "fp32"

    def evaluation_epochs(self) -> list[int]:
        """The epochs evaluated during training (epoch 0, the untrained floor, aside): every
        `eval_every_epochs` and the last, within the last phase (earlier phases cannot act yet)."""
        first = self.epochs - self.phases[-1].epochs + 1 if self.phases else 1
        return [e for e in range(first, self.epochs + 1) if e % self.eval_every_epochs == 0 or e == self.epochs]

    def __post_init__(self):
        _at_least(self, epochs=1, batch_size=1, eval_every_epochs=1, checkpoint_every_epochs=1, num_workers=0,
                  warmup_steps=0)
        _positive(self, lr=self.lr, ema_power=self.ema_power)
        if not (math.isfinite(self.weight_decay) and self.weight_decay >= 0):
            raise ValueError(f"weight_decay must be a finite number of at least 0, got {self.weight_decay}")
        if not 0 <= self.ema_max_decay <= 1:
            raise ValueError(f"ema_max_decay must be in [0, 1], got {self.ema_max_decay}")
        if not all(0 <= beta < 1 for beta in self.betas):  # Adam's moment decays
            raise ValueError(f"betas must each be in [0, 1), got {list(self.betas)}")
        if self.grad_clip is not None:
            _positive(self, grad_clip=self.grad_clip)
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule must be one of {', '.join(LR_SCHEDULES)}, got {self.lr_schedule!r}")
        if self.phases and sum(p.epochs for p in self.phases) != self.epochs:
            raise HarnessError("train.epochs must equal the sum of train.phases' epochs")


@dataclass(frozen=True)
class EvalConfig:
    episodes: int
    workers: int
    max_episode_steps: int | None  # None: the suite's protocol cap; a budget may lower it
    videos: int
    # k of the per-seed top-k metric; None: the suite's protocol k (Section 4.1.1: 5 on Meta-World).
    # A budget that evaluates too rarely for the protocol's k names a smaller one, never a larger.
    top_k: int | None = None
    # Episodes a worker runs side by side in lockstep, one batched inference for all of them
    # (synchronous execution; 1: one episode after another).
    batch: int = 1
    # Training goes on while the worker processes evaluate a snapshot of the weights (its result is
    # recorded when it arrives, at the latest before the next evaluation or checkpoint): the same
    # outcomes as evaluating between epochs (separate processes, fixed seeds), less wall time.
    overlap: bool = False

    # Settings added after runs were recorded: left out of the JSON form (and so of the config hash)
    # while at their default, so every earlier record keeps its hash.
    OMITTED_AT_DEFAULT = ("top_k", "batch", "overlap")

    def __post_init__(self):
        _at_least(self, episodes=1, workers=1, videos=0, batch=1)
        if self.top_k is not None:
            _at_least(self, top_k=1)
        if self.max_episode_steps is not None:
            _at_least(self, max_episode_steps=1)


@dataclass(frozen=True)
class VisionProbeConfig:
    """Vision reliance (harness.evaluate.vision): the policy's own training loss on held-out windows
    with its true visual input and with that input shuffled across windows, measured as it trains."""

    demos: int = 5  # held-out demonstrations, collected once per task like the training demos
    # Their seed block (harness.seeding.demo_episode_seed): disjoint from the training demos' (checked).
    demo_seed: int = MAX_SEED
    windows: int = 256  # chosen from the held-out demos with a fixed generator: the same for every method
    shuffles: int = 3  # derangements of the visual input; the spread of reliance over them is recorded
    every_epochs: int = 5  # and at epoch 0 and the last epoch
    batch_size: int = 64

    def __post_init__(self):
        _at_least(self, demos=1, demo_seed=0, windows=2, shuffles=1, every_epochs=1, batch_size=1)
        if self.demo_seed > MAX_SEED:
            raise ValueError(f"demo_seed must be at most {MAX_SEED}, got {self.demo_seed}")

    def epochs(self, last_epoch: int) -> list[int]:
        """The epochs probed: 0 (untrained), every `every_epochs` and the last."""
        return [e for e in range(last_epoch + 1) if e % self.every_epochs == 0 or e == last_epoch]


@dataclass(frozen=True)
class RunConfig:
    budget: str
    suite: str
    policy: str
    demo_seed: int
    demos: int
    image_size: tuple[int, int]
    horizons: WindowSpec
    train: TrainConfig
    eval: EvalConfig
    diffusion: dict[str, Any]
    policy_options: dict[str, Any] = field(default_factory=dict)
    # The suite camera the demos are rendered from and the policy is evaluated with (None: the
    # suite's default). Part of the config hash: every method of a comparison sees one camera.
    camera: str | None = None
    # Vision reliance measured during training; None: not measured (and left out of the JSON form,
    # so records written before it keep their hash).
    vision_probe: VisionProbeConfig | None = None

    def __post_init__(self):
        check_path_name(self.budget, "budget name")
        _at_least(self, demos=1, demo_seed=0)
        if self.demo_seed > MAX_SEED:
            raise ValueError(f"demo_seed must be at most {MAX_SEED}, got {self.demo_seed}")
        if self.vision_probe is not None and self.vision_probe.demo_seed == self.demo_seed:
            raise ValueError(f"vision_probe.demo_seed {self.demo_seed} is the training demos' demo_seed: the "
                             "probe's windows must come from held-out demonstrations")
        if len(self.image_size) != 2 or min(self.image_size) < 8:
            raise ValueError(f"image_size must be [height, width], each at least 8, got {list(self.image_size)}")

    def to_dict(self) -> dict[str, Any]:
        """JSON form; horizons as the budget writes them, so config hashes stay comparable."""
        values = json.loads(json.dumps({**dataclasses.asdict(self), "horizons": self.horizons.to_budget()}))
        defaults = {f.name: f.default for f in dataclasses.fields(EvalConfig)}
        for key in EvalConfig.OMITTED_AT_DEFAULT:
            if values["eval"][key] == defaults[key]:
                del values["eval"][key]
        if values["vision_probe"] is None:
            del values["vision_probe"]
        return values

    def hash(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:16]

    @classmethod
    def from_dict(cls, values: dict[str, Any], where: str = "run config") -> RunConfig:
        """The inverse of `to_dict` (a run record's `config`)."""
        if not isinstance(values, dict):
            raise HarnessError(f"{where}: expected a mapping, got {type(values).__name__}")
        missing = [key for key in ("train", "eval", "horizons") if key not in values]
        if missing:
            raise HarnessError(f"{where}: missing key(s) {', '.join(missing)}")
        values = {**values, "train": train_config(values["train"], f"{where}: train"),
                  "eval": from_mapping(EvalConfig, values["eval"], f"{where}: eval"),
                  "horizons": WindowSpec.from_budget(values["horizons"], f"{where}: horizons"),
                  "vision_probe": _vision_probe(values.get("vision_probe"), f"{where}: vision_probe")}
        return from_mapping(cls, values, where)


LR_SCHEDULES = ("cosine", "one_cycle", "constant")


def train_config(block: Any, where: str) -> TrainConfig:
    """A budget's (or a record's) `train:` block, its `phases` as TrainingPhases."""
    block = _mapping(block, where)
    return from_mapping(TrainConfig, {**block, "phases": _phases(block.get("phases", ()), where)}, where)


def _phases(phases: Any, where: str) -> tuple[TrainingPhase, ...]:
    if not isinstance(phases, (list, tuple)):
        raise HarnessError(f"{where}: phases should be a list, got {type(phases).__name__}")
    return tuple(from_mapping(TrainingPhase, phase, f"{where}: phases[{i}]") for i, phase in enumerate(phases))


def _vision_probe(block: Any, where: str) -> VisionProbeConfig | None:
    """A `vision_probe:` block (absent or null: not measured)."""
    return None if block is None else from_mapping(VisionProbeConfig, _mapping(block, where), where)


def _at_least(config, **minimums: int) -> None:
    """Range checks of integer settings (types are checked by schema.from_mapping first)."""
    for key, minimum in minimums.items():
        value = getattr(config, key)
        if value < minimum:
            raise ValueError(f"{key} must be at least {minimum}, got {value}")


def _positive(config, **values: float) -> None:
    for key, value in values.items():
        if not (math.isfinite(value) and value > 0):  # inf passes `> 0` and fails deep inside torch
            raise ValueError(f"{key} must be a positive finite number, got {value}")


def _mapping(value: Any, where: str) -> dict[str, Any]:
    """A budget section: a mapping (an absent or empty one is {}), else one error naming it."""
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise HarnessError(f"{where} must be a mapping, got {type(value).__name__} {value!r}")
    return value


def _merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    merged = copy.deepcopy(base)
    for key, value in (override or {}).items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def load_budget(name_or_path: str, _extending: tuple[str, ...] = ()) -> dict[str, Any]:
    """A budget's sections, read from a packaged name or a .yaml path. `extends: NAME` (a packaged
    budget or a path, relative to the extending file) starts from that budget's sections; this one's
    values replace it key by key (nested mappings merged)."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml"):
        if not path.exists():
            raise HarnessError(f"budget file {path} does not exist")
        try:
            text, source = path.read_text(encoding="utf-8"), str(path)
        except UnicodeDecodeError as exc:
            raise HarnessError(f"budget file {path} is not UTF-8 text") from exc
        except OSError as exc:
            raise HarnessError(f"budget file {path} cannot be read ({exc.strerror})") from exc
    elif name_or_path in BUDGET_NAMES:
        text = (resources.files("harness") / "configs" / "budgets" / f"{name_or_path}.yaml").read_text()
        source = f"budget {name_or_path}"
    else:
        raise HarnessError(f"unknown budget {name_or_path!r}; known: {', '.join(BUDGET_NAMES)} or a .yaml path")
    try:
        raw = load_yaml(text, source)
    except yaml.YAMLError as exc:
        raise HarnessError(f"{source}: invalid YAML ({exc.__class__.__name__})") from exc
    if not isinstance(raw, dict) or "name" not in raw or ("defaults" not in raw and "extends" not in raw):
        raise HarnessError(f"{source}: a budget needs `name` and `defaults` (or `extends`)")
    unknown = sorted(set(raw) - {"name", "description", "extends", "defaults", "suites", "resources"})
    if unknown:
        raise HarnessError(f"{source}: unknown top-level key(s) {', '.join(unknown)}")
    if not isinstance(raw.get("description", ""), str):
        raise HarnessError(f"{source}: description should be text, got {type(raw['description']).__name__}")
    # Sections normalised to mappings (an empty one reads {}), so resolving never meets a None.
    raw["defaults"] = _mapping(raw.get("defaults"), f"{source}: defaults")
    raw["suites"] = _mapping(raw.get("suites"), f"{source}: suites")
    for suite, block in raw["suites"].items():
        block = raw["suites"][suite] = dict(_mapping(block, f"{source}: suites.{suite}"))
        if "groups" in block:
            groups = _mapping(block["groups"], f"{source}: suites.{suite}.groups")
            block["groups"] = {group: _mapping(values, f"{source}: suites.{suite}.groups.{group}")
                               for group, values in groups.items()}
    raw["_source"] = source
    if "extends" in raw:
        raw = _extended(raw, path.parent if path.suffix in (".yaml", ".yml") else None, (*_extending, source))
    return raw


def _extended(raw: dict[str, Any], folder: Path | None, chain: tuple[str, ...]) -> dict[str, Any]:
    """`raw` over the budget it extends (its defaults, suites and resources merged key by key)."""
    source, parent = raw["_source"], raw.pop("extends")
    if not isinstance(parent, str):
        raise HarnessError(f"{source}: extends should name a budget, got {type(parent).__name__} {parent!r}")
    if parent not in BUDGET_NAMES and folder is not None and not Path(parent).is_absolute():
        parent = str(folder / parent)
    if parent in chain or f"budget {parent}" in chain:
        raise HarnessError(f"{source}: extends {parent}, which extends it back ({' -> '.join(chain)})")
    base = load_budget(parent, chain)
    merged = {key: _merge(base.get(key) or {}, raw.get(key) or {}) for key in ("defaults", "suites", "resources")}
    return {**raw, **merged, "description": raw.get("description", base.get("description", ""))}


@dataclass(frozen=True)
class JobResources:
    """What one job of a grid asks its backend for (Ray: num_cpus / num_gpus). Not part of a run's
    identity: the same run may execute anywhere."""

    cpus: float = 1.0
    gpus: float = 0.0

    def __post_init__(self):
        if not all(math.isfinite(v) and v >= 0 for v in (self.cpus, self.gpus)):
            raise ValueError(f"resources must be non-negative finite numbers, got cpus={self.cpus}, gpus={self.gpus}")


@dataclass(frozen=True)
class BudgetResources:
    train: JobResources = field(default_factory=JobResources)
    collect: JobResources = field(default_factory=JobResources)


def budget_resources(budget: str | dict[str, Any]) -> BudgetResources:
    """The budget's `resources:` block ({train: {cpus, gpus}, collect: {cpus, gpus}}), defaults 1 CPU."""
    raw = load_budget(budget) if isinstance(budget, str) else budget
    block = raw.get("resources") or {}
    where = f"{raw['_source']}: resources"
    check_keys(BudgetResources, block, where)
    return BudgetResources(**{kind: from_mapping(JobResources, values or {}, f"{where}: {kind}")
                              for kind, values in block.items()})


def variants() -> dict[str, dict[str, Any]]:
    """Named ablation variants (harness/configs/variants.yaml): base policy, label, option overrides."""
    text = (resources.files("harness") / "configs" / "variants.yaml").read_text()
    return yaml.safe_load(text) or {}


def ablation_variants() -> set[str]:
    """The variants that ablate a method: every variant but the controls (`control: true`, the blind
    control), which the methods' tables show beside the methods."""
    return {name for name, variant in variants().items() if not variant.get("control", False)}


def base_policy(name: str) -> str:
    """The registered policy behind a policy or variant name."""
    return variants().get(name, {}).get("policy", name)


def resolve(budget: str | dict[str, Any], suite: str, policy: str, group: str | None = None) -> RunConfig:
    """defaults <- suites[suite] <- suites[suite].groups[group]; then the policy's options, and a
    variant's overrides on top of its base policy's (and the budget's options for the variant itself
    on top of those)."""
    raw = load_budget(budget) if isinstance(budget, str) else budget
    source = raw["_source"]
    suite_block = dict((raw.get("suites") or {}).get(suite, {}))
    group_block = (suite_block.pop("groups", None) or {}).get(group, {})
    merged = _merge(_merge(raw["defaults"], suite_block), group_block)
    variant = variants().get(policy)
    base = variant["policy"] if variant else policy
    for section in ("train", "eval", "diffusion", "horizons"):
        _mapping(merged.get(section), f"{source}: {section}")
    # Per-policy diffusion settings (e.g. DP3's sample prediction), keyed by the base policy.
    policy_diffusion = _policy_block(merged.pop("policy_diffusion", None), base, f"{source}: policy_diffusion")
    if policy_diffusion:
        merged["diffusion"] = {**merged["diffusion"], **policy_diffusion}
    # Per-policy training settings (e.g. CARP's phases), keyed by the base policy too.
    policy_train = _policy_block(merged.pop("policy_train", None), base, f"{source}: policy_train")
    if policy_train:
        merged["train"] = {**merged["train"], **policy_train}
        if policy_train.get("phases"):
            phases = _phases(policy_train["phases"], f"{source}: policy_train.{base}")
            merged["train"]["epochs"] = sum(phase.epochs for phase in phases)
    budget_policies = merged.pop("policies", None)
    policy_options = _policy_block(budget_policies, policy, f"{source}: policies")
    if variant is not None:
        # The base policy's options, the variant's overrides, then the budget's own for the variant
        # (e.g. a budget that p-masks DP's proprioception keeps it for the blind control).
        policy_options = {**_policy_block(budget_policies, variant["policy"], f"{source}: policies"),
                          **variant.get("options", {}), **policy_options}
    try:
        train = train_config(merged.pop("train"), f"{source}: train")
        evaluation = from_mapping(EvalConfig, merged.pop("eval"), f"{source}: eval")
        horizons = WindowSpec.from_budget(merged.pop("horizons"), source)
        probe = _vision_probe(merged.pop("vision_probe", None), f"{source}: vision_probe")
        return from_mapping(RunConfig, {"budget": raw["name"], "suite": suite, "policy": policy, "train": train,
                                  "eval": evaluation, "horizons": horizons, "policy_options": policy_options,
                                  "vision_probe": probe, **merged}, source)
    except KeyError as exc:
        raise HarnessError(f"{source}: missing section {exc}") from exc
    except TypeError as exc:
        raise HarnessError(f"{source}: {exc}") from exc


def _policy_block(section: Any, policy: str, where: str) -> dict[str, Any]:
    """One policy's entry of a per-policy section (policies, policy_train, policy_diffusion)."""
    return _mapping(_mapping(section, where).get(policy), f"{where}.{policy}")


def native_image_size(suite: str) -> tuple[int, int]:
    """The image size of the paper's protocol for a suite (the `paper` budget's, Appendix A): the
    default of `harness collect` and of an env made without a size."""
    raw = load_budget("paper")
    size = (raw.get("suites") or {}).get(suite, {}).get("image_size", raw["defaults"]["image_size"])
    return int(size[0]), int(size[1])


def parse_options(specs: list[str] | None) -> dict[str, dict[str, Any]]:
    """`--option POLICY.KEY=VALUE` flags -> {policy: {key: value}}; values are read as YAML."""
    options: dict[str, dict[str, Any]] = {}
    for spec in specs or []:
        name, sep, text = spec.partition("=")
        policy, dot, key = name.partition(".")
        if not sep or not dot or not policy or not key:
            raise HarnessError(f"--option {spec!r}: expected POLICY.KEY=VALUE, e.g. dp_dinov2.weights=random")
        try:
            options.setdefault(policy, {})[key] = load_yaml(text, f"--option {name}")
        except yaml.YAMLError as exc:
            raise HarnessError(f"--option {spec!r}: the value is not valid YAML") from exc
    return options


def check_option_policies(options: dict[str, dict[str, Any]], policies: Sequence[str], which: str) -> None:
    """Every `--option` names one of `policies` (`which` says what they are, for the error)."""
    stray = sorted(set(options) - set(policies))
    if stray:
        raise HarnessError(f"--option names {', '.join(stray)}, which is not {which} ({', '.join(policies)})")


def with_options(config: RunConfig, options: dict[str, dict[str, Any]]) -> RunConfig:
    """The config with command-line policy options on top of the budget's (they change its hash)."""
    extra = options.get(config.policy)
    return dataclasses.replace(config, policy_options={**config.policy_options, **extra}) if extra else config
