"""The one trainer every policy uses: AdamW, warm-up + cosine / one-cycle LR, EMA, optional gradient
clipping, evaluation every E epochs, an atomic `latest` checkpoint, resume, tqdm and JSONL logs, on
any device and in fp32, bf16 or fp16 autocast (harness.devices).

Policies trained in phases (`Policy.training_phases`, e.g. CARP's tokenizer then transformer)
get one optimiser and LR schedule per phase over that phase's parameters, from the budget's
`train.phases`; evaluations run in the last phase only (and at epoch 0).

The checkpoint is the source of truth: it holds the weights, optimiser, scheduler, EMA, RNG states
and the training and evaluation histories. `eval.jsonl` and `train.jsonl` are rewritten from it,
so a crash between an evaluation and its checkpoint redoes only unfinished work, never a finished
evaluation twice.
"""

from __future__ import annotations

import copy
import dataclasses
import random
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset
from tqdm import tqdm

from harness.atomic import write_atomic, write_jsonl_atomic
from harness.budgets import TrainConfig
from harness.data.sampler import WindowSampler
from harness.devices import autocast, grad_scaler
from harness.errors import HarnessError
from harness.runs import EpochRow, EvalResult, Evaluation, VisionReliance
from harness.schema import from_mapping
from harness.train.loggers import NoLogger


class WindowDataset(Dataset):
    def __init__(self, sampler: WindowSampler):
        self.sampler = sampler

    def __len__(self) -> int:
        return len(self.sampler)

    def __getitem__(self, index: int) -> dict[str, np.ndarray]:
        return self.sampler[index]


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def make_optimizer(parameters, config: TrainConfig, total_steps: int):
    optimizer = torch.optim.AdamW(parameters, lr=config.lr, betas=tuple(config.betas),
                                  weight_decay=config.weight_decay)
    if config.lr_schedule == "one_cycle":
        scheduler = torch.optim.lr_scheduler.OneCycleLR(optimizer, max_lr=config.lr, total_steps=total_steps)
    elif config.lr_schedule in ("cosine", "constant"):
        from diffusers.optimization import get_scheduler

        name = "cosine" if config.lr_schedule == "cosine" else "constant_with_warmup"
        scheduler = get_scheduler(name, optimizer, num_warmup_steps=config.warmup_steps,
                                  num_training_steps=total_steps)
    else:
        raise HarnessError(f"unknown lr_schedule {config.lr_schedule!r}; known: cosine, one_cycle, constant")
    return optimizer, scheduler


@dataclass(frozen=True)
class Phase:
    name: str
    first_epoch: int
    last_epoch: int


def plan_phases(policy, config: TrainConfig) -> list[Phase]:
    """The budget's phases, checked against the ones the policy trains in."""
    wanted = tuple(policy.training_phases)
    given = tuple(p.name for p in config.phases)
    if not wanted and not given:
        return [Phase("main", 1, config.epochs)]
    if given != wanted:
        raise HarnessError(f"{type(policy).__name__} trains in phases {', '.join(wanted) or '(none)'}; "
                           f"the budget's train.phases gives {', '.join(given) or '(none)'}")
    phases, first = [], 1
    for phase in config.phases:
        phases.append(Phase(phase.name, first, first + phase.epochs - 1))
        first += phase.epochs
    return phases


@dataclass
class TrainState:
    epoch: int = 0  # epochs completed
    step: int = 0
    train_history: list[EpochRow] | None = None
    eval_history: list[Evaluation] | None = None
    vision_history: list[VisionReliance] | None = None
    # Wall seconds of fit() over every session, up to the last checkpoint (or fit()'s end): training, probes
    # and the waits for evaluations, each once (an `eval.overlap` evaluation runs beside the epochs). None
    # when resumed from a checkpoint older than the field.
    work_wall_seconds: float | None = 0.0


class PendingEvaluation(Protocol):
    """An evaluation that may still run beside training (harness.evaluate.evaluator.PendingEvaluation)."""

    def done(self) -> bool: ...

    def result(self) -> EvalResult: ...


# (weights to evaluate, epoch) -> its result, or an evaluation of a snapshot of them still running.
EvaluateFn = Callable[[torch.nn.Module, int], EvalResult | PendingEvaluation]
# (weights to probe, epoch, step) -> a vision-reliance measurement (harness.evaluate.vision.measure).
ProbeFn = Callable[[torch.nn.Module, int, int], VisionReliance]


class Trainer:
    def __init__(self, policy, sampler: WindowSampler, config: TrainConfig, run_dir, seed: int,
                 evaluate: EvaluateFn | None = None, progress: bool = True,
                 on_epoch_end: Callable[[int], None] | None = None, logger=None, config_hash: str = "",
                 device: torch.device | str = "cpu", probe: ProbeFn | None = None,
                 probe_epochs: tuple[int, ...] = ()):
        self.device = torch.device(device)
        self.policy = policy.to(self.device)
        self.config = config
        self.run_dir = run_dir
        self.seed = seed
        self.evaluate = evaluate
        self.probe = probe
        self._probe_epochs = set(probe_epochs) if probe is not None else set()
        self.progress = progress
        self.on_epoch_end = on_epoch_end
        seed_everything(seed)
        self.loader = DataLoader(WindowDataset(sampler), batch_size=config.batch_size, shuffle=True, drop_last=False,
                                 num_workers=config.num_workers, generator=torch.Generator().manual_seed(seed),
                                 persistent_workers=config.num_workers > 0, pin_memory=self.device.type == "cuda")
        self.steps_per_epoch = len(self.loader)
        self.total_steps = max(1, config.epochs * self.steps_per_epoch)
        self.phases = plan_phases(policy, config)
        self._evaluation_epochs = set(config.evaluation_epochs())
        self.ema_policy = copy.deepcopy(policy).requires_grad_(False) if config.ema else None
        self._start_phase(0)
        self.ema = None
        if config.ema:
            from diffusers.training_utils import EMAModel

            self.ema = EMAModel(policy.parameters(), decay=config.ema_max_decay, use_ema_warmup=True,
                                power=config.ema_power)
        self.scaler = grad_scaler(self.device, config.precision)
        self.state = TrainState(train_history=[], eval_history=[], vision_history=[])
        self.data_wait_seconds = 0.0
        self.step_seconds = 0.0
        self.logger = logger or NoLogger()
        # The run's config hash, carried by every checkpoint: resuming under another config is refused.
        self.config_hash = config_hash
        self.resumed_at_epoch: int | None = None  # set by fit(): the epoch its checkpoint had reached
        # The evaluation handed to `evaluate` and not yet recorded: (epoch, step, its line's note, it).
        self._pending: tuple[int, int, str, EvalResult | PendingEvaluation] | None = None
        self._clock = time.perf_counter()  # since the last tick of work_wall_seconds (fit() restarts it)

    def _start_phase(self, index: int) -> None:
        """A fresh optimiser and LR schedule over the phase's parameters."""
        phase = self.phases[index]
        self.policy.set_phase(phase.name)
        if self.ema_policy is not None:  # what is evaluated and probed computes the same phase's loss
            self.ema_policy.set_phase(phase.name)
        steps = max(1, (phase.last_epoch - phase.first_epoch + 1) * self.steps_per_epoch)
        self.optimizer, self.scheduler = make_optimizer(list(self.policy.phase_parameters(phase.name)),
                                                        self.config, steps)
        self.phase_index = index

    def _phase_of(self, epoch: int) -> int:
        return next(i for i, p in enumerate(self.phases) if p.first_epoch <= epoch <= p.last_epoch)

    def eval_policy(self) -> torch.nn.Module:
        """The weights evaluated and shipped: the EMA average when EMA is on."""
        if self.ema is None:
            return self.policy
        self.ema.copy_to(self.ema_policy.parameters())
        live = dict(self.policy.named_parameters())
        for name, parameter in self.ema_policy.named_parameters():
            if name in self.policy.ema_excluded:
                parameter.data.copy_(live[name].data)
        return self.ema_policy

    # --- checkpointing -------------------------------------------------------------------------
    def save(self) -> None:
        """The checkpoint at the current epoch. An evaluation of an earlier epoch still running is waited
        for (its weights are gone from the checkpoint); one of this epoch's is kept if it has ended and
        else left out: a resumed run evaluates the checkpoint's weights again."""
        if self._pending is not None:
            self._collect(wait=self._pending[0] < self.state.epoch)
        payload = {
            "epoch": self.state.epoch, "step": self.state.step, "phase": self.phase_index,
            "config_hash": self.config_hash, "precision": self.config.precision,
            "scaler": self.scaler.state_dict(),
            "policy": self.policy.state_dict(), "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(), "ema": self.ema.state_dict() if self.ema else None,
            # The histories in their JSONL form, as checkpoints of every earlier version hold them.
            "train_history": [row.to_json() for row in self.state.train_history],
            "eval_history": [row.to_json() for row in self.state.eval_history],
            "vision_history": [dataclasses.asdict(v) for v in self.state.vision_history],
            "work_wall_seconds": self._tick_work_wall(),
            "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate(),
                    "loader": self.loader.generator.get_state(),
                    "cuda": torch.cuda.get_rng_state_all() if self.device.type == "cuda" else None},
        }
        write_atomic(self.run_dir.checkpoint, lambda tmp: torch.save(payload, tmp))
        write_jsonl_atomic(self.run_dir.eval_log, payload["eval_history"])
        write_jsonl_atomic(self.run_dir.train_log, payload["train_history"])
        if self.state.vision_history:
            write_jsonl_atomic(self.run_dir.vision_log, payload["vision_history"])

    def load(self) -> bool:
        path = self.run_dir.checkpoint
        if not path.exists():
            return False
        try:
            payload = torch.load(path, map_location="cpu", weights_only=False)
        except Exception as exc:
            raise HarnessError(f"checkpoint {path} is unreadable ({exc.__class__.__name__}); "
                               "re-run with --restart to start the run again") from exc
        written_by = payload.get("config_hash", "") if isinstance(payload, dict) else ""
        if written_by != self.config_hash:
            raise HarnessError(f"checkpoint {path} was written under config {written_by or '(none)'}, this run's is "
                               f"{self.config_hash or '(none)'}; re-run with --restart to start it afresh")
        try:
            self.policy.load_state_dict(payload["policy"])
        except Exception as exc:
            raise HarnessError(f"checkpoint {path} does not fit this policy ({exc.__class__.__name__}); "
                               "re-run with --restart to start the run again") from exc
        self._start_phase(payload.get("phase", 0))  # the optimiser state below is that phase's
        self.optimizer.load_state_dict(payload["optimizer"])
        self.scheduler.load_state_dict(payload["scheduler"])
        if self.ema is not None and payload["ema"] is not None:
            self.ema.load_state_dict(payload["ema"])
            self.ema.to(self.device)  # a checkpoint from another device resumes here
        if payload.get("scaler"):
            self.scaler.load_state_dict(payload["scaler"])
        if self.device.type == "cuda" and payload["rng"].get("cuda") is not None:
            torch.cuda.set_rng_state_all(payload["rng"]["cuda"])
        torch.set_rng_state(payload["rng"]["torch"])
        np.random.set_state(payload["rng"]["numpy"])
        random.setstate(payload["rng"]["python"])
        self.loader.generator.set_state(payload["rng"]["loader"])
        # Checkpoints written before the probe existed carry no vision history.
        vision = [from_mapping(VisionReliance, row, f"{path}: vision_history")
                  for row in payload.get("vision_history", [])]
        train = [EpochRow.from_json(row, f"{path}: train_history") for row in payload["train_history"]]
        evaluations = [Evaluation.from_json(row, f"{path}: eval_history") for row in payload["eval_history"]]
        self.state = TrainState(payload["epoch"], payload["step"], train, evaluations, vision,
                                payload.get("work_wall_seconds"))
        return True

    def _tick_work_wall(self) -> float | None:
        """Add the wall time since the last tick to the run's work and return it (None: not known)."""
        now = time.perf_counter()
        if self.state.work_wall_seconds is not None:
            self.state.work_wall_seconds += now - self._clock
        self._clock = now
        return self.state.work_wall_seconds

    # --- the loop -----------------------------------------------------------------------------
    def _train_epoch(self, bar) -> dict[str, float]:
        self.policy.train()
        sums: dict[str, float] = {}
        waited = time.perf_counter()
        for batch in self.loader:
            started = time.perf_counter()
            self.data_wait_seconds += started - waited
            self.policy.set_training_progress(self.state.step / self.total_steps)
            batch = {key: value.to(self.device, non_blocking=True) for key, value in batch.items()}
            with autocast(self.device, self.config.precision):
                loss, metrics = self.policy.compute_loss(batch)
            loss = loss.float()  # the loss and everything after the forward pass stay fp32
            self.optimizer.zero_grad(set_to_none=True)
            self.scaler.scale(loss).backward()
            self.scaler.unscale_(self.optimizer)
            # None: no clipping (Diffusion Policy's and DP3's loops do not clip); the norm is logged either way.
            max_norm = self.config.grad_clip if self.config.grad_clip is not None else float("inf")
            grad_norm = torch.nn.utils.clip_grad_norm_(self.policy.parameters(), max_norm)
            self.scaler.step(self.optimizer)
            self.scaler.update()
            self.scheduler.step()
            if self.ema is not None:
                self.ema.step(self.policy.parameters())
            self.state.step += 1
            metrics = {**metrics, "grad_norm": float(grad_norm)}
            for key, value in metrics.items():
                sums[key] = sums.get(key, 0.0) + value
            bar.update(1)
            bar.set_postfix(loss=f"{metrics['loss']:.4f}")
            waited = time.perf_counter()
            self.step_seconds += waited - started
        return {key: value / max(1, self.steps_per_epoch) for key, value in sums.items()}

    def _is_eval_epoch(self, epoch: int) -> bool:
        return epoch in self._evaluation_epochs

    def _probe(self, epoch: int) -> str:
        """Vision reliance of the evaluated weights at this epoch; the note the epoch's line ends with."""
        probe = self.probe(self.eval_policy(), epoch, self.state.step)
        self.state.vision_history.append(probe)
        self.logger.log({"vision/reliance": probe.reliance, "vision/loss_true": probe.loss_true}, self.state.step)
        return f", vision reliance {probe.reliance:+.3f} ± {probe.reliance_std:.3f}"

    def _evaluate(self, epoch: int, note: str = "") -> None:
        self._collect(wait=True)  # one evaluation at a time (`eval.overlap` runs it beside training)
        self._pending = (epoch, self.state.step, note, self.evaluate(self.eval_policy(), epoch))
        self.save()  # an evaluation is never lost once done; one still running is redone from this checkpoint

    def _collect(self, wait: bool) -> None:
        """Record the evaluation handed to the evaluator if it has ended (`wait`: once it has)."""
        if self._pending is None:
            return
        epoch, step, note, pending = self._pending
        if isinstance(pending, EvalResult) or wait or pending.done():
            result = pending if isinstance(pending, EvalResult) else pending.result()
            self._pending = None
            self.state.eval_history.append(Evaluation(epoch, step, result))
            tqdm.write(f"epoch {epoch}: success {100 * result.success_rate:.0f}% ({len(result.episodes)} episodes)"
                       f"{note}")
            self.logger.log({"eval/success_rate": result.success_rate}, step)

    def fit(self) -> TrainState:
        resumed = self.load()
        self._clock = time.perf_counter()
        self.resumed_at_epoch = self.state.epoch if resumed else None
        done_epochs = {row.epoch for row in self.state.eval_history}
        probed_epochs = {probe.epoch for probe in self.state.vision_history}
        with tqdm(total=self.total_steps, initial=self.state.step, desc="train", unit="step",
                  disable=not self.progress) as bar:
            if resumed:
                bar.write(f"resumed from {self.run_dir.checkpoint} at epoch {self.state.epoch}")
            # The untrained weights are probed only before the first epoch (a resumed run's are trained).
            untrained = self.state.epoch == 0 and 0 in self._probe_epochs and 0 not in probed_epochs
            note = self._probe(0) if untrained else ""
            if self.evaluate is not None and self.config.eval_untrained and self.state.epoch == 0 \
                    and 0 not in done_epochs:
                self._evaluate(0, note)
            elif note:
                bar.write(f"epoch 0{note}")
                self.save()
            # A checkpoint written while its own epoch's evaluation still ran (`eval.overlap`) holds the
            # weights to evaluate again.
            if self.evaluate is not None and self.state.epoch > 0 and self._is_eval_epoch(self.state.epoch) \
                    and self.state.epoch not in done_epochs:
                self._evaluate(self.state.epoch)
            for epoch in range(self.state.epoch + 1, self.config.epochs + 1):
                if self._phase_of(epoch) != self.phase_index:
                    self._start_phase(self._phase_of(epoch))
                    bar.write(f"epoch {epoch}: phase {self.phases[self.phase_index].name}")
                started, cpu_started = time.perf_counter(), time.process_time()
                metrics = self._train_epoch(bar)
                row = EpochRow(epoch, self.state.step, self.phases[self.phase_index].name,
                               self.scheduler.get_last_lr()[0], time.perf_counter() - started,
                               time.process_time() - cpu_started, metrics)
                self.state.train_history.append(row)
                self.logger.log({f"train/{key}": value for key, value in row.to_json().items()}, self.state.step)
                self.state.epoch = epoch
                note = f", loss {metrics['loss']:.4f}"
                probed = epoch in self._probe_epochs
                if probed:
                    note += self._probe(epoch)
                self._collect(wait=False)  # an evaluation that ended during this epoch
                if self.evaluate is not None and self._is_eval_epoch(epoch) and epoch not in done_epochs:
                    self._evaluate(epoch, note)
                elif probed or epoch % self.config.checkpoint_every_epochs == 0 or epoch == self.config.epochs:
                    if probed:
                        bar.write(f"epoch {epoch}{note}")
                    self.save()  # a probe, like an evaluation, is kept once done
                if self.on_epoch_end is not None:
                    self.on_epoch_end(epoch)
            if self._pending is not None:  # the last evaluation, still running beside the last epochs
                self._collect(wait=True)
                self.save()
        self._tick_work_wall()
        self.logger.close()
        return self.state

    def data_wait_share(self) -> float:
        total = self.data_wait_seconds + self.step_seconds
        return self.data_wait_seconds / total if total else 0.0
