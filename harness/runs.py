"""A run: its identity, its typed record, and the directory that holds it.

    <root>/<suite>/<task>/<policy>/<budget>/seed_<k>/
        run.json             the RunRecord: identity, resolved config and hash, dataset, provenance,
                             evaluation history, metrics, timings, status (running | complete | failed | interrupted)
        eval.jsonl           one line per evaluation during training (epoch, success rate, episodes,
                             seconds, cpu_seconds)
        train.jsonl          one line per epoch (loss, lr, seconds, cpu_seconds)
        vision.jsonl         one line per vision-reliance probe (harness.evaluate.vision)
        checkpoints/latest.pt   resumable training state
        checkpoints/policy.pt   the final (EMA) weights that evaluation and analysis load
        eval_weights.pt      weights handed to evaluation worker processes
        eval_<N>[_<mode>].json  re-evaluations (`harness eval`)
        videos/*.mp4
        reliance_by_input.json  `harness analyze reliance`: the final weights' reliance on each input
        offline_fit[_<mode>].json  `harness analyze fit`: the final weights' executed-action error on
                             demos (a mode: an inference-only `--option`, as `harness eval` names its files)
        analysis/            `harness analyze spectrum` output
        tensorboard/, wandb/ the optional logger's files

The runner writes records, `harness eval`, the spectrum analysis and the report read them,
`harness export` copies a finished run's small files (`RunDir.record_files`) to a folder to commit,
and nothing else knows a file name of a run directory.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import traceback
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

from harness.atomic import now, remove_stale_temps, write_atomic, write_json_atomic
from harness.budgets import RunConfig
from harness.errors import HarnessError
from harness.schema import check_keys, check_path_name, from_mapping
from harness.suites.base import SuiteConfig

STATUSES = ("running", "complete", "failed", "interrupted")


@dataclass(frozen=True, order=True)
class RunIdentity:
    """What a run is; the report keys its rows by these fields."""

    suite: str
    task: str
    policy: str  # a registered policy or an ablation variant
    budget: str
    seed: int

    @property
    def relative_path(self) -> Path:
        """Where the run lies in a results store (RunDir.of)."""
        return Path(self.suite, self.task, self.policy, self.budget, f"seed_{self.seed}")

    def __post_init__(self):
        for what in ("suite", "task", "policy", "budget"):
            check_path_name(getattr(self, what), what)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise HarnessError(f"seed {self.seed!r} must be a non-negative integer")


@dataclass(frozen=True)
class DatasetRef:
    path: str
    content_hash: str  # recomputed from the data before training unless `verified` is false (--no-verify)
    episodes: int
    frames: int
    expert_success_rate: float | None = None
    verified: bool = False


@dataclass(frozen=True)
class EpisodeResult:
    """One closed-loop evaluation episode."""

    seed: int
    success: bool
    length: int  # environment steps it ran
    steps_per_second: float


@dataclass(frozen=True)
class EvalResult:
    """What one evaluation of a policy's weights found (the evaluator's answer; `harness eval` writes
    it with its settings as eval_<N>[_<mode>].json)."""

    success_rate: float
    episodes: tuple[EpisodeResult, ...] = ()
    # What the evaluation cost: its wall seconds, and the CPU seconds of this process and of its
    # workers since their last evaluation (a new worker's start-up included).
    seconds: float | None = None
    cpu_seconds: float | None = None

    def to_json(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "episodes": [dataclasses.asdict(e) for e in self.episodes]}

    @classmethod
    def from_json(cls, values: Any, where: str) -> EvalResult:
        check_keys(cls, values, where)
        episodes = tuple(from_mapping(EpisodeResult, e, f"{where}: episodes") for e in values.get("episodes", ()))
        return from_mapping(cls, {**values, "episodes": episodes}, where)


@dataclass(frozen=True)
class Evaluation:
    """One evaluation during training, at the end of an epoch (0: the untrained weights): a line of
    eval.jsonl, and a row of the trainer's evaluation history."""

    epoch: int
    step: int
    result: EvalResult

    @property
    def success_rate(self) -> float:
        return self.result.success_rate

    def to_json(self) -> dict[str, Any]:
        """The flat form eval.jsonl holds: epoch and step beside the result's fields."""
        return {"epoch": self.epoch, "step": self.step, **self.result.to_json()}

    @classmethod
    def from_json(cls, values: Any, where: str) -> Evaluation:
        if not isinstance(values, dict):
            raise HarnessError(f"{where}: an evaluation must be a JSON object")
        rest = {k: v for k, v in values.items() if k not in ("epoch", "step")}
        return from_mapping(cls, {"epoch": values.get("epoch"), "step": values.get("step"),
                                  "result": EvalResult.from_json(rest, where)}, where)


@dataclass(frozen=True)
class EpochRow:
    """One training epoch: a line of train.jsonl, and a row of the trainer's training history."""

    epoch: int
    step: int  # optimiser steps after it
    phase: str
    lr: float
    # The epoch's cost (this process's, DataLoader workers aside), kept through every resume; None in
    # rows older than the fields.
    seconds: float | None
    cpu_seconds: float | None
    # The policy's own loss terms and the gradient norm, averaged over the epoch's steps (keys vary by
    # policy; train.jsonl holds them beside the fields above).
    metrics: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        fixed = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "metrics"}
        return {**fixed, **self.metrics}

    @classmethod
    def from_json(cls, values: Any, where: str) -> EpochRow:
        if not isinstance(values, dict):
            raise HarnessError(f"{where}: an epoch row must be a JSON object")
        names = [f.name for f in dataclasses.fields(cls) if f.name != "metrics"]
        fixed = {"seconds": None, "cpu_seconds": None, **{k: v for k, v in values.items() if k in names}}
        return from_mapping(cls, {**fixed, "metrics": {k: v for k, v in values.items() if k not in names}}, where)


@dataclass(frozen=True)
class CurvePoint:
    """An evaluation's epoch and success rate: the learning curve a run record keeps."""

    epoch: int
    success_rate: float


@dataclass(frozen=True)
class RunMetrics:
    """A run's metrics, from its evaluation history (harness.jobs.runner.policy_metrics)."""

    top_k: int
    success_top_k: float | None
    success_final: float | None
    success_untrained: float | None
    evaluations: tuple[CurvePoint, ...]


@dataclass(frozen=True)
class VisionReliance:
    """One vision-reliance probe (harness.evaluate.vision) of a policy's weights (the EMA copy that is
    evaluated), at one point of training."""

    epoch: int
    step: int
    reliance: float  # mean over derangements of (shuffled - true) / true
    reliance_std: float  # population std over the derangements
    loss_true: float
    loss_shuffled: float  # mean over derangements
    windows: int
    # Per denoising stage (H3DP: stage k conditions on f̂_k), the reliance of the windows whose sampled
    # timestep falls in it; empty for a policy with one condition along the reverse process.
    reliance_by_stage: tuple[float, ...] = ()
    # The visual features' mean per-dimension std across the held-out frames, and that std over their
    # root mean square (scale-free); None for a blind policy.
    feature_std: float | None = None
    feature_relative_std: float | None = None
    seconds: float = 0.0  # what the probe cost, counted in the run's work like its epochs and evaluations
    cpu_seconds: float = 0.0


@dataclass(frozen=True)
class KeysShuffled:
    """The held-out loss's relative rise with `keys` taken from other windows (harness.report.input_reliance)."""

    keys: tuple[str, ...]
    reliance: float
    reliance_std: float
    reliance_by_stage: tuple[float, ...]


@dataclass(frozen=True)
class InputReliance:
    """What `harness analyze reliance` writes (reliance_by_input.json)."""

    epoch: int
    step: int
    windows: int
    shuffles: int
    vision_dataset_hash: str
    loss_true: float
    rows: tuple[KeysShuffled, ...]
    recorded_reliance: float | None  # the run's last probe; None where training measured none
    code_sha: str  # the checkout that measured this (the run's own code is in its record)
    device: str

    def to_json(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, values: dict, where: str) -> InputReliance:
        if not isinstance(values, dict) or not isinstance(values.get("rows"), list):
            raise HarnessError(f"{where}: not a reliance-by-input record")
        rows = tuple(from_mapping(KeysShuffled, row, f"{where}: rows[{i}]") for i, row in enumerate(values["rows"]))
        return dataclasses.replace(from_mapping(cls, {**values, "rows": ()}, where), rows=rows)

    def of_record(self, record: RunRecord) -> bool:
        """Whether this is the reliance of this record's final weights: analysed on its held-out demos,
        its all-visual row the record's last probe."""
        final = record.vision_final
        return (record.vision_dataset is not None and final is not None
                and self.vision_dataset_hash == record.vision_dataset.content_hash
                and self.recorded_reliance == final.reliance)

    def reliance_on(self, key: str) -> float | None:
        """The reliance with `key` alone shuffled; None where the policy has no such input."""
        return next((row.reliance for row in self.rows if row.keys == (key,)), None)


@dataclass(frozen=True)
class ActionFit:
    """What `harness analyze fit` writes (offline_fit.json): the final weights' executed actions' mean
    absolute error (environment units) against the demonstrator's, on windows of the run's training
    demos and of its held-out demos (unseen layouts), beside always predicting the training windows'
    mean action. Held-out fields are None where the run has no held-out demos (trained without the
    vision probe); `held_out_shuffled` also where the policy has no visual input."""

    record_finished: str  # the record's `finished`: which training's weights these are
    dataset_hash: str
    vision_dataset_hash: str | None
    windows: int  # of the training demos
    held_out_windows: int | None
    seed: int  # the reverse process's noise and the derangement
    training_policy: float
    training_mean_action: float
    held_out_policy: float | None
    held_out_shuffled: float | None  # every visual input from another window, the same noise
    held_out_mean_action: float | None
    code_sha: str  # the checkout that measured this (the run's own code is in its record)
    device: str
    policy_options: dict[str, Any] = field(default_factory=dict)  # `--option`s over the run's own

    def to_json(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, values: dict, where: str) -> ActionFit:
        if not isinstance(values, dict):
            raise HarnessError(f"{where}: not an offline-fit record")
        return from_mapping(cls, values, where)

    def of_record(self, record: RunRecord) -> bool:
        """Whether these are the errors of this record's final weights on its own demos."""
        held_out = record.vision_dataset.content_hash if record.vision_dataset is not None else None
        return (self.record_finished == record.finished and self.dataset_hash == record.dataset.content_hash
                and self.vision_dataset_hash == held_out)


@dataclass(frozen=True)
class Layout:
    """Where an episode's task object starts (Suite.task_object_position), by the episode's seed."""

    seed: int
    object_position: tuple[float, ...]


@dataclass(frozen=True)
class Layouts:
    """Success by layout: the evaluation episodes' initial object positions, and the mean of the
    training demonstrations' (a blind policy succeeds only near it)."""

    demo_mean: tuple[float, ...]
    demo_std: tuple[float, ...]
    evaluation: tuple[Layout, ...]


@dataclass(frozen=True)
class RunTimings:
    seconds_this_session: float
    steps: int
    data_wait_share: float
    dataset_in_memory: bool
    # CPU seconds of the run's processes (training and evaluation workers) this session; None in
    # records older than the field.
    cpu_seconds_this_session: float | None = None
    # The run's training epochs and evaluations, wall and CPU seconds summed over every session that
    # ran them (from the histories its checkpoints carry): a resumed run's whole cost, less its set-up
    # and the work an interruption threw away. None where a history row predates the fields.
    work_seconds: float | None = None
    work_cpu_seconds: float | None = None
    # The wall seconds of that work, each second once: with `eval.overlap` an evaluation runs beside the
    # epochs, so work_seconds counts its time twice. None in records older than the field.
    work_wall_seconds: float | None = None

    @staticmethod
    def work_of(costs: list[float | None]) -> float | None:
        """The sum of the seconds of the rows of the training, evaluation and vision histories; None
        when a row predates them."""
        return None if any(v is None for v in costs) else float(sum(costs))


# A run's record is stamped `started` just before its timer starts: a one-session run's start and
# finish lie no further apart than its session's seconds and this.
ONE_SESSION_SLACK_SECONDS = 60


def work_cost(record) -> tuple[float | None, float | None]:
    """A finished run's (wall, CPU) seconds over all its sessions: its recorded work (training and
    evaluations), else, for a record older than that field that ran in one session, that session's
    (set-up included); None where neither is known. One session: no resume recorded, and its start
    and finish no further apart than that session's time and some set-up (records from before
    `resumed_at_epochs` name no resume).

    Wall time is the work's wall clock (`work_wall_seconds`). A record older than that field has only
    the sum of its epochs' and evaluations' seconds, which is the wall time only where evaluations did
    not run beside the epochs (`eval.overlap` off); with overlap, its one session's time stands in."""
    timings = record.timings
    if timings is None:
        return None, None
    span = ((datetime.fromisoformat(record.finished) - datetime.fromisoformat(record.started)).total_seconds()
            if record.started and record.finished else float("inf"))  # no times: not known to be one session
    one_session = not record.resumed_at_epochs and span <= timings.seconds_this_session + ONE_SESSION_SLACK_SECONDS
    summed_wall = None if record.config.eval.overlap else timings.work_seconds
    wall = timings.work_wall_seconds if timings.work_wall_seconds is not None else summed_wall
    return tuple(work if work is not None else session if one_session else None
                 for work, session in ((wall, timings.seconds_this_session),
                                       (timings.work_cpu_seconds, timings.cpu_seconds_this_session)))


@dataclass
class RunRecord:
    identity: RunIdentity
    group: str
    config: RunConfig
    config_hash: str
    dataset: DatasetRef
    suite_config: SuiteConfig  # the suite as the run used it (a custom suite YAML included)
    simulator_versions: dict[str, str]
    code_sha: str
    python: str
    platform: str
    packages: dict[str, str]
    started: str
    cpu: str = ""  # provenance.cpu(); empty in records written before it was recorded
    status: str = "running"
    device: str = "cpu"  # where it trained (cpu, cuda:N); precision: the autocast dtype of its forward pass
    device_name: str = ""
    precision: str = "fp32"
    updated: str | None = None
    finished: str | None = None
    policy_provenance: dict[str, Any] = field(default_factory=dict)
    # sha256 of the policy's source files (provenance.source_files) when it trained: the report
    # compares it with today's files to mark rows of other code, dirty trees included.
    policy_source_hash: str | None = None
    top_k: int | None = None
    success_top_k: float | None = None
    success_final: float | None = None
    success_untrained: float | None = None
    evaluations: list[CurvePoint] = field(default_factory=list)
    # The epoch each later session resumed from its checkpoint at (after a kill, a retry, Ctrl-C).
    resumed_at_epochs: list[int] = field(default_factory=list)
    parameters: int | None = None
    # Vision reliance over training (empty where the budget measures none or the record predates it),
    # and the held-out demonstrations it was measured on.
    vision: list[VisionReliance] = field(default_factory=list)
    vision_dataset: DatasetRef | None = None
    layouts: Layouts | None = None  # None where the suite names no task object position
    timings: RunTimings | None = None
    weights: str | None = None
    error: str | None = None
    traceback: str | None = None

    @property
    def finished_ok(self) -> bool:
        return self.status == "complete" and self.success_top_k is not None

    def set_metrics(self, metrics: RunMetrics) -> None:
        self.top_k, self.success_top_k = metrics.top_k, metrics.success_top_k
        self.success_final, self.success_untrained = metrics.success_final, metrics.success_untrained
        self.evaluations = list(metrics.evaluations)

    @property
    def vision_final(self) -> VisionReliance | None:
        """The last probe of training (the final weights'), None where none was measured."""
        return self.vision[-1] if self.vision else None

    def to_json(self) -> dict[str, Any]:
        """The flat JSON form of run.json (identity fields at the top level)."""
        values = dataclasses.asdict(self)
        identity = values.pop("identity")
        return json.loads(json.dumps({**identity, **values, "config": self.config.to_dict()}))

    @classmethod
    def from_json(cls, values: Any, where: str) -> RunRecord:
        """The inverse of `to_json`; an unknown or missing key or a wrong type is one HarnessError
        naming `where` (the same check as for budgets and suites, harness.schema)."""
        if not isinstance(values, dict):
            raise HarnessError(f"{where}: a run record must be a JSON object")
        identity_keys = [f.name for f in dataclasses.fields(RunIdentity)]
        identity = from_mapping(RunIdentity, {k: values[k] for k in identity_keys if k in values}, where)
        rest = {k: v for k, v in values.items() if k not in identity_keys}
        check_keys(cls, {**rest, "identity": identity}, where)
        evaluations = rest.get("evaluations", [])
        timings = rest.get("timings")
        vision_dataset, layouts = rest.get("vision_dataset"), rest.get("layouts")
        record = cls(**{**rest, "identity": identity,
                        "config": RunConfig.from_dict(rest["config"], f"{where}: config"),
                        "dataset": from_mapping(DatasetRef, rest["dataset"], f"{where}: dataset"),
                        "suite_config": SuiteConfig.from_record(rest["suite_config"], f"{where}: suite_config"),
                        "evaluations": [from_mapping(CurvePoint, e, f"{where}: evaluations") for e in evaluations],
                        "vision": [from_mapping(VisionReliance, v, f"{where}: vision") for v in rest.get("vision", [])],
                        "vision_dataset": None if vision_dataset is None else
                        from_mapping(DatasetRef, vision_dataset, f"{where}: vision_dataset"),
                        "layouts": None if layouts is None else _layouts(layouts, f"{where}: layouts"),
                        "timings": None if timings is None else from_mapping(RunTimings, timings, f"{where}: timings")})
        if record.status not in STATUSES:
            raise HarnessError(f"{where}: status {record.status!r} is not one of {', '.join(STATUSES)}")
        return record


def _layouts(values: Any, where: str) -> Layouts:
    check_keys(Layouts, values, where)
    evaluation = tuple(from_mapping(Layout, layout, f"{where}: evaluation") for layout in values["evaluation"])
    return from_mapping(Layouts, {**values, "evaluation": evaluation}, where)


class RunDir:
    """Every path of one run directory."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.record_path = self.path / "run.json"
        self.eval_log = self.path / "eval.jsonl"
        self.train_log = self.path / "train.jsonl"
        self.vision_log = self.path / "vision.jsonl"
        self.checkpoint = self.path / "checkpoints" / "latest.pt"
        self.weights = self.path / "checkpoints" / "policy.pt"
        self.eval_weights = self.path / "eval_weights.pt"
        self.videos = self.path / "videos"
        self.tensorboard = self.path / "tensorboard"
        self.analysis = self.path / "analysis"
        self.reliance_by_input = self.path / "reliance_by_input.json"
        self.offline_fit = self.offline_fit_in(None)
        self.lock = self.path / ".lock"

    @classmethod
    def of(cls, root: Path, identity: RunIdentity) -> RunDir:
        return cls(Path(root) / identity.relative_path)

    def evaluations(self) -> list[Evaluation]:
        """The evaluations during training (eval.jsonl; empty before the first)."""
        return [Evaluation.from_json(row, f"{self.eval_log}: line {i + 1}")
                for i, row in enumerate(read_jsonl(self.eval_log))]

    def epochs(self) -> list[EpochRow]:
        """The training epochs so far (train.jsonl; empty before the first)."""
        return [EpochRow.from_json(row, f"{self.train_log}: line {i + 1}")
                for i, row in enumerate(read_jsonl(self.train_log))]

    def record_files(self) -> list[Path]:
        """The files that describe the run and are small enough to commit: its logs, its
        re-evaluations, its analyses (reliance by input, offline fit) and run.json, last (a copy cut short
        in between holds no record). Never weights, checkpoints, videos or a dashboard's files."""
        logs = [path for path in (self.eval_log, self.train_log, self.vision_log) if path.exists()]
        analyses = ([self.reliance_by_input] if self.reliance_by_input.exists() else []) + sorted(
            path for path in self.path.glob("offline_fit*.json") if not path.is_dir())
        return (logs + sorted(path for path in self.path.glob("eval_*.json") if not path.is_dir()) + analyses
                + [self.record_path])

    def offline_fit_in(self, mode_label: str | None) -> Path:
        """`harness analyze fit`'s file for a mode (an `--option` over the run's own); `offline_fit`
        for the run as it trained, the one the report tables."""
        return self.path / f"offline_fit{'_' + mode_label if mode_label else ''}.json"

    def reevaluation(self, episodes: int, mode_label: str | None) -> Path:
        return self.path / f"eval_{episodes}{'_' + mode_label if mode_label else ''}.json"

    def record(self) -> RunRecord | None:
        return read_record(self.record_path) if self.record_path.exists() else None

    def input_reliance(self) -> InputReliance | None:
        """`harness analyze reliance`'s record of this run; None where it has none."""
        return _read_analysis(self.reliance_by_input, InputReliance)

    def action_fit(self) -> ActionFit | None:
        """`harness analyze fit`'s record of this run; None where it has none."""
        return _read_analysis(self.offline_fit, ActionFit)

    def write_record(self, record: RunRecord) -> None:
        record.updated = now()
        write_json_atomic(self.record_path, record.to_json())

    def mark_failed(self, record: RunRecord, exc: BaseException) -> None:
        record.status = "failed"
        record.error = f"{exc.__class__.__name__}: {exc}"
        record.traceback = traceback.format_exc(limit=20)
        self.write_record(record)

    def mark_interrupted(self, record: RunRecord, exc: BaseException) -> None:
        """Stopped from outside (Ctrl-C, SIGTERM): not a failure of the run, which resumes from its
        last checkpoint when asked again."""
        record.status = "interrupted"
        signal = "SIGTERM" if exc.__class__.__name__ == "Terminated" else "Ctrl-C"
        record.error = f"{exc.__class__.__name__}: stopped by {signal}"
        record.traceback = None
        self.write_record(record)


def read_jsonl(path: Path) -> list[Any]:
    """The rows of a JSON Lines file; none where it does not exist."""
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]


def read_record(path: Path) -> RunRecord:
    try:
        values = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:  # OSError: a folder named run.json, say
        raise HarnessError(f"{path} is not a readable run record ({exc.__class__.__name__}); "
                           "move it away to re-run") from exc
    return RunRecord.from_json(values, str(path))


def run_records(root: Path) -> list[tuple[RunRecord, Path]]:
    """Every readable run record under `root`, finished or not (sorted by path); unreadable ones are
    named and skipped."""
    found = []
    for path in sorted(Path(root).rglob("run.json")):
        try:
            found.append((read_record(path), path.parent))
        except HarnessError as exc:
            print(f"warning: skipping {exc}")
    return found


def finished_records(root: Path) -> list[tuple[RunRecord, Path]]:
    """Every complete run record under `root` (sorted by path); unreadable ones are named and skipped."""
    return [(record, path) for record, path in run_records(root) if record.finished_ok]


@dataclass(frozen=True)
class ExportedRun:
    source: Path
    destination: Path
    files: tuple[Path, ...]  # the source files to copy; none where the destination holds them already


@dataclass(frozen=True)
class ExportPlan:
    runs: list[ExportedRun]
    # Run records not exported and why: unfinished (running, failed, interrupted) or unreadable.
    left_out: list[tuple[Path, str]]


def plan_export(runs: Path, into: Path) -> ExportPlan:
    """What `harness export` copies: every finished run's record files under `runs`, each to its place
    under `into` (laid out as RunDir.of lays out a results store, so `harness report --runs into` reads
    them). Checked in full before anything is written: a destination holding a different version of
    a file, a folder that cannot be made there, a record file that is not a regular file, and a run
    found twice are each an error, and nothing is copied."""
    runs, into = Path(runs), Path(into)
    if not runs.is_dir():
        raise HarnessError(f"--runs {runs} is not a folder")
    if into.exists() and not into.is_dir():
        raise HarnessError(f"--into {into} is a file, not a folder")
    if into.resolve().is_relative_to(runs.resolve()) or runs.resolve().is_relative_to(into.resolve()):
        raise HarnessError(f"--into {into} and --runs {runs} lie one inside the other: the runs would be read "
                           "twice by the next export or report")
    found = run_records(runs)
    read = {path for _, path in found}
    left_out = [(path.parent.relative_to(runs), "unreadable") for path in sorted(runs.rglob("run.json"))
                if path.parent not in read]
    left_out += [(path.relative_to(runs), record.status) for record, path in found if not record.finished_ok]
    planned: dict[RunIdentity, ExportedRun] = {}
    problems = []
    for record, path in found:
        if not record.finished_ok:
            continue
        if record.identity in planned:
            raise HarnessError(f"two finished runs of {record.identity.relative_path}: "
                               f"{planned[record.identity].source} and {path}; give --runs one of them")
        destination = RunDir.of(into, record.identity).path
        problems += _unwritable(destination)
        to_copy = []
        for file in RunDir(path).record_files():
            there = destination / file.name
            if not file.is_file() or file.is_symlink():
                problems.append(f"{file} is not a regular file")
            elif there.is_dir() or there.is_symlink():
                problems.append(f"{there} is in the way (not a regular file)")
            elif not there.exists():
                to_copy.append(file)
            elif there.read_bytes() != file.read_bytes():
                problems.append(f"{there} differs from {file}")
        planned[record.identity] = ExportedRun(path, destination, tuple(to_copy))
    if problems:
        raise HarnessError(f"{len(problems)} problem(s), nothing was copied; first: {problems[0]} (move it away, "
                           "or export into another folder)")
    if not planned:
        raise HarnessError(f"no finished run under {runs} ({len(left_out)} left out)")
    return ExportPlan(list(planned.values()), left_out)


def _unwritable(folder: Path) -> list[str]:
    """Why `folder` could not be made and written to: a file where one of its folders should be, or
    the nearest existing folder not writable."""
    for existing in (folder, *folder.absolute().parents):
        if existing.exists() or existing.is_symlink():
            if not existing.is_dir():
                return [f"{existing} is a file where a folder should be"]
            return [] if os.access(existing, os.W_OK | os.X_OK) else [f"{existing} is not writable"]
    return []


def export_records(plan: ExportPlan) -> None:
    """Copy what `plan_export` planned, each file atomically, run.json last in each run (a dead
    export's temp files are cleared first)."""
    for run in plan.runs:
        remove_stale_temps(run.destination)
        for file in run.files:
            write_atomic(run.destination / file.name, lambda tmp, file=file: shutil.copyfile(file, tmp))


@dataclass
class FinishedRun:
    """A finished run loaded for re-use: its record, suite, dataset and policy with its final weights
    (loaded onto the CPU first, whatever device wrote them, then moved to the one asked for)."""

    run_dir: RunDir
    record: RunRecord
    # The config the policy was built from: the record's, with load_finished's options over it. What
    # rebuilds the policy elsewhere (evaluation workers) must read this one, not record.config.
    config: RunConfig
    suite: Any
    context: Any
    policy: Any  # final (EMA) weights, in eval mode
    dataset: Any

    def held_out_demos(self):
        """The demo store of the run's vision probe (held-out demos), refused where it cannot be found
        or its content is not the one the run was probed on."""
        from harness.data.demo_store import DemoDataset

        reference = self.record.vision_dataset
        try:
            location = dataset_location(self.run_dir, reference)
        except HarnessError as exc:
            raise HarnessError(f"{exc} (the held-out demos of its vision probe: `harness run` collects them, from "
                               f"demo seed {self.config.vision_probe.demo_seed}, into its --data folder)") from exc
        store = DemoDataset(location)
        if store.content_hash != reference.content_hash:
            raise HarnessError(f"{store.path} is not the held-out demo store of its vision probe this run was probed "
                               f"on (hash {store.content_hash[:12]}, the record's {reference.content_hash[:12]})")
        return store


def _read_analysis(path: Path, cls):
    """An analysis file beside a record (`cls.from_json`); None where there is none, one clear error
    where it is damaged."""
    if not path.exists():
        return None
    try:
        values = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise HarnessError(f"{path} cannot be read ({exc.__class__.__name__})") from exc
    return cls.from_json(values, str(path))


def finished_record(path: Path) -> RunRecord:
    """The record of a run with finished weights; one HarnessError for a folder that is not a run or
    a run not finished (what load_finished, and an analysis before it picks a device, check first)."""
    run_dir = RunDir(path)
    if not run_dir.record_path.exists():
        raise HarnessError(f"{path} is not a run directory (no run.json)")
    record = read_record(run_dir.record_path)
    if record.status != "complete" or not run_dir.weights.exists():
        raise HarnessError(f"{path} has no finished weights (status {record.status!r})")
    return record


def load_finished(path: Path, device: str = "cpu", options: dict[str, dict[str, Any]] | None = None) -> FinishedRun:
    """`options` ({policy: {key: value}}, as `--option` parses them) change the policy built around
    the weights, for an inference-only change such as H3DP's `hierarchical_action`; one that changes
    the weights' shapes fails to load, one that acts only in training changes nothing."""
    import torch

    from harness import registry
    from harness.budgets import check_option_policies, with_options
    from harness.data.demo_store import DemoDataset
    from harness.policy_factory import build_policy, policy_config, policy_context_for

    run_dir = RunDir(path)
    record = finished_record(path)
    config = record.config
    if options:
        check_option_policies(options, [config.policy], "this run's policy")
        config = with_options(config, options)
        policy_config(config)  # an unknown key or a bad value: one error before anything loads
    suite = registry.get("suites", config.suite)(record.suite_config)
    dataset = DemoDataset(dataset_location(run_dir, record.dataset))
    context = policy_context_for(config, suite, dataset)
    policy = build_policy(config, context)
    try:
        state = torch.load(run_dir.weights, map_location="cpu", weights_only=True)
        policy.load_state_dict(state)
    except Exception as exc:  # truncated, foreign or garbage files all end here
        raise HarnessError(f"{run_dir.weights} cannot be loaded ({exc.__class__.__name__}); "
                           "re-run training with `harness train` to rewrite it") from exc
    if policy.training_phases:  # finished weights are the last phase's (CARP: its loss is the transformer's)
        policy.set_phase(policy.training_phases[-1])
    return FinishedRun(run_dir, record, config, suite, context, policy.to(device).eval(), dataset)


def _results_root(run_dir: RunDir) -> Path | None:
    """The results root of a run directory laid out by RunDir.of (<root>/<suite>/<task>/<policy>/<budget>/seed_<k>)."""
    parents = run_dir.path.absolute().parents
    return parents[4] if len(parents) > 4 else None


def stored_dataset_path(run_dir: RunDir, dataset: Path) -> str:
    """A dataset's path as a record stores it: relative to the results root, so the record finds it from
    any folder a command is started in and names no folder of the machine it ran on."""
    return os.path.relpath(Path(dataset).absolute(), _results_root(run_dir))


def dataset_location(run_dir: RunDir, dataset: DatasetRef) -> Path:
    """Where a run's dataset is, whichever folder a command is started in: relative to the results root
    (stored_dataset_path); for an older record, relative to the folder `harness run` was started in,
    which was this one or, normally, one holding the results (`--out runs`). A miss names every path
    tried."""
    stored = Path(dataset.path)
    if stored.is_absolute():
        candidates = [stored]
    else:
        here, root = run_dir.path.absolute(), _results_root(run_dir)
        candidates = [root / stored] if root is not None else []
        candidates += [Path.cwd() / stored, *(folder / stored for folder in here.parents)]
    candidates = list(dict.fromkeys(Path(os.path.normpath(c)) for c in candidates))
    for candidate in candidates:
        if candidate.exists():
            return candidate
    raise HarnessError(f"{run_dir.record_path}: its dataset {dataset.path} is not found; tried "
                       + ", ".join(map(str, candidates)))

