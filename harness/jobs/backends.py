"""Where the jobs of a grid execute: `local` (in this process, one after another: the embedded
default, no server) or `ray` (a local Ray started here, or a cluster joined with --address /
RAY_ADDRESS). Named "backends" so they are not confused with the action-chunk executors of
harness.evaluate.executors.

Both run the same job functions: a collection job per dataset first, then the training jobs, each
writing only inside its own run directory (atomically, under its lock), so the results root may be
a shared filesystem. A job that fails is recorded in its run directory and the others go on. On Ray
each job asks for the CPUs/GPUs of its budget's `resources` block, and a job whose worker process
died is retried (`max_retries`) and resumes from its own `latest` checkpoint.
"""

from __future__ import annotations

import abc
import os
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from harness.budgets import BudgetResources
from harness.errors import HarnessError
from harness.jobs import BACKENDS
from harness.jobs.grid import CollectJob, Grid, TrainJob
from harness.locks import Lock
from harness.runs import RunDir

# Retries of a job whose worker died (killed, out of memory, a lost node); its run resumes from its checkpoint.
MAX_RETRIES = 3
# How long joining a cluster may take to answer (a TCP connection to its address) before one error says so:
# Ray's own connection retries run for minutes, and ignore Ctrl-C while they do.
CONNECT_SECONDS = 10
# Environment the job processes need as the driver has it (headless GL, OpenMP's waiting, imports).
FORWARDED_ENV = ("MUJOCO_GL", "MUJOCO_EGL_DEVICE_ID", "OMP_WAIT_POLICY", "PYTHONPATH", "H3DP_DINOV2_WEIGHTS",
                 "HF_HOME", "TORCH_HOME", "WANDB_MODE")


@dataclass(frozen=True)
class JobSettings:
    """What every job of one grid shares (picklable: it travels to Ray workers)."""

    out_root: Path
    data_root: Path
    device: str = "auto"
    logger: str = "none"
    restart: bool = False
    verify: bool = True


def collect_job(job: CollectJob, settings: JobSettings) -> str:
    """Collect (or verify) one dataset; returns its path."""
    from harness.jobs.runner import ensure_demos

    dataset, _ = ensure_demos(job.suite, job.task, job.config, settings.data_root, progress=False,
                              verify=settings.verify)
    return str(dataset.path)


def train_job(job: TrainJob, settings: JobSettings, dataset: str | None = None) -> tuple[str, str]:
    """One run; returns (status, message): done | skipped (another live process holds it) | failed.
    `dataset` is the collection job's result (Ray passes it only so the run waits for its demos)."""
    from harness.jobs.runner import run_one

    try:
        record = run_one(job.suite, job.task, job.config, job.seed, settings.out_root, settings.data_root,
                         progress=False, logger=settings.logger, restart=settings.restart, verify=settings.verify,
                         device=settings.device)
    except HarnessError as exc:
        return "failed", str(exc)
    return ("skipped", "in use by another process") if record is None else ("done", "")


class GridBackend(abc.ABC):
    name: str

    @abc.abstractmethod
    def run(self, grid: Grid, settings: JobSettings, resources: BudgetResources,
            progress: bool = True) -> dict[str, tuple[str, str]]:
        """Execute the grid; returns each training job's (status, message) by its identity."""


class _Progress:
    """One bar over the grid: done / running / failed / skipped (held by another process) / queued,
    with tqdm's ETA."""

    def __init__(self, total: int, enabled: bool):
        self.bar = tqdm(total=total, desc="grid", unit="job", disable=not enabled, file=sys.stdout)
        self.counts = {"done": 0, "failed": 0, "skipped": 0}
        self.total = total

    def update(self, running: int, finished: str | None = None, message: str = "") -> None:
        if finished is not None:
            self.counts[finished] += 1
            self.bar.update(1)
            if finished == "failed":
                self.bar.write(f"failed: {message}")
        queued = self.total - sum(self.counts.values()) - running
        self.bar.set_postfix(**self.counts, running=running, queued=queued)

    def close(self) -> None:
        self.bar.close()


class LocalBackend(GridBackend):
    name = "local"

    def run(self, grid, settings, resources, progress=True):
        failed_demos = {}
        for job in grid.collect_jobs(settings.data_root):
            try:
                collect_job(job, settings)
            except HarnessError as exc:  # its training jobs fail on it, without collecting it again
                print(f"error: {exc}", file=sys.stderr)
                failed_demos[job.key(settings.data_root)] = str(exc)
        bar = _Progress(len(grid.train), progress)
        outcomes = {}
        try:
            for job in grid.train:
                bar.update(running=1)
                reason = failed_demos.get(job.collect.key(settings.data_root))
                status, message = (("failed", f"no demos ({reason})") if reason is not None
                                   else train_job(job, settings))
                outcomes[str(job.identity)] = (status, message)
                bar.update(running=0, finished=status, message=message)
        finally:
            bar.close()
        return outcomes


class RayBackend(GridBackend):
    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None):
        self.address = address or os.environ.get("RAY_ADDRESS")
        self.num_cpus = num_cpus
        self.stop_signals: list[BaseException] = []  # what the harness's SIGTERM handler raised under Ray

    def _check_reachable(self) -> None:
        """One error within CONNECT_SECONDS when nothing answers at --address (host:port, ray://host:port)."""
        if self.address in ("auto", "local"):
            return
        host, _, port = self.address.removeprefix("ray://").rpartition(":")
        if not host or not port.isdigit():
            raise HarnessError(f"--address {self.address!r} must be host:port or ray://host:port")
        try:
            socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_SECONDS).close()
        except OSError as exc:
            reason = "no answer" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
            raise HarnessError(f"cannot reach the Ray cluster at {self.address} ({reason} within "
                               f"{CONNECT_SECONDS} s)") from exc

    def _start(self):
        try:
            import ray
        except ImportError as exc:
            raise HarnessError("--backend ray needs Ray: pip install -e '.[ray]'") from exc
        if self.address:
            self._check_reachable()
        env = {key: os.environ[key] for key in FORWARDED_ENV if key in os.environ}
        # Ray installs its own SIGTERM handler (its node's shutdown, then a stack dump and abort: exit 134);
        # the harness's (raise Terminated: the grid stops, its runs are recorded interrupted, exit 143) is
        # put back, and what it raised is kept: Ray turns an exception raised while it waits into a
        # KeyboardInterrupt.
        harness_sigterm = signal.getsignal(signal.SIGTERM)

        def on_sigterm(signum, frame):
            try:
                harness_sigterm(signum, frame)
            except BaseException as exc:
                self.stop_signals.append(exc)
                raise

        try:
            context = ray.init(address=self.address, num_cpus=None if self.address else self.num_cpus,
                               runtime_env={"env_vars": env}, log_to_driver=False, include_dashboard=None)
        except ConnectionError as exc:
            raise HarnessError(f"cannot reach the Ray cluster at {self.address} ({exc})") from exc
        finally:
            if callable(harness_sigterm) and threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGTERM, on_sigterm)
        url = getattr(context, "dashboard_url", None)
        print(f"ray: {'joined ' + self.address if self.address else 'started a local Ray'} with "
              f"{ray.cluster_resources().get('CPU', 0):g} CPUs, {ray.cluster_resources().get('GPU', 0):g} GPUs"
              + (f"; dashboard http://{url}" if url else ""))
        return ray

    def _check_feasible(self, ray, resources: BudgetResources) -> None:
        """A job no node can hold would wait forever: on the local Ray, one error before any is submitted;
        on a joined cluster (an autoscaler may add nodes), a warning."""
        total = ray.cluster_resources()
        for kind, need in (("train", resources.train), ("collect", resources.collect)):
            for what, asked, key in (("CPUs", need.cpus, "CPU"), ("GPUs", need.gpus, "GPU")):
                if asked > total.get(key, 0):
                    message = (f"the budget's resources.{kind} asks {asked:g} {what} per job; this Ray has "
                               f"{total.get(key, 0):g}")
                    if not self.address:
                        raise HarnessError(f"{message} (--ray-cpus, or the budget's resources block)")
                    print(f"warning: {message}: its jobs wait until the cluster grows")

    def run(self, grid, settings, resources, progress=True):
        ray = self._start()
        bar = None
        pending: dict = {}
        datasets: dict = {}
        stopped = None
        try:
            self._check_feasible(ray, resources)
            def remote(fn, need):
                return ray.remote(max_retries=MAX_RETRIES)(fn).options(num_cpus=need.cpus, num_gpus=need.gpus)

            collect, train = remote(collect_job, resources.collect), remote(train_job, resources.train)
            datasets = {job.key(settings.data_root): collect.remote(job, settings)
                        for job in grid.collect_jobs(settings.data_root)}
            # A training job takes its dataset's reference as an argument: Ray starts it once the demos exist.
            pending = {train.remote(job, settings, datasets[job.collect.key(settings.data_root)]): job
                       for job in grid.train}
            capacity = max(1, int(ray.cluster_resources().get("CPU", 1) // max(resources.train.cpus, 1e-9)))
            bar = _Progress(len(pending), progress)
            outcomes = {}
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
                running = min(len(pending), capacity)
                for ref in ready:
                    job = pending.pop(ref)
                    try:
                        status, message = ray.get(ref)
                    except ray.exceptions.RayError as exc:  # its demos failed, or retries ran out
                        status, message = "failed", f"{job.identity}: {exc.__class__.__name__}: {exc}"
                    outcomes[str(job.identity)] = (status, message)
                    bar.update(running=min(len(pending), capacity), finished=status, message=message)
                if not ready:
                    bar.update(running=running)
            return outcomes
        except KeyboardInterrupt as exc:  # Ctrl-C / SIGTERM: stop the grid; finished runs stay as they are
            stopped = self.stop_signals[0] if self.stop_signals else exc
            for ref in [*pending, *datasets.values()]:  # its worker killed: the runs it held are recorded below
                ray.cancel(ref, force=True)
            raise stopped from None
        finally:
            if bar is not None:
                bar.close()
            ray.shutdown()
            if stopped is not None:
                _record_killed_runs(list(pending.values()), settings.out_root, stopped)


# How long a stopped grid waits, in all, for its killed workers to exit and let go of their runs' locks:
# neither Ray's force-cancel nor its shutdown waits for a worker process to end.
KILLED_WORKER_EXIT_SECONDS = 20.0


def _record_killed_runs(jobs: list[TrainJob], out_root: Path, exc: BaseException) -> None:
    """The runs of the jobs a stop cancelled, left `running` with no process behind them: recorded
    `interrupted` (by Ctrl-C or SIGTERM, as `exc` says), as a stop of the local backend records them. A
    run's lock is free once its killed worker has exited; one still held after KILLED_WORKER_EXIT_SECONDS
    (a worker on an unreachable node, or a job another process held all along) keeps its record."""
    deadline = time.monotonic() + KILLED_WORKER_EXIT_SECONDS
    for job in jobs:
        run_dir = RunDir.of(out_root, job.identity)
        if not run_dir.record_path.exists():
            continue
        lock = Lock(run_dir.lock)
        while not lock.acquire(wait=False):
            if time.monotonic() > deadline:
                break
            time.sleep(0.2)
        else:
            try:
                record = run_dir.record()
                if record is not None and record.status == "running":
                    run_dir.mark_interrupted(record, exc)
            except HarnessError:  # an unreadable record: the next run of it says so
                pass
            finally:
                lock.release()


def make_backend(name: str, address: str | None = None, num_cpus: int | None = None) -> GridBackend:
    if name == "local":
        if address or num_cpus:
            raise HarnessError("--address and --ray-cpus are Ray's: use them with --backend ray")
        return LocalBackend()
    if name == "ray":
        return RayBackend(address, num_cpus)
    raise HarnessError(f"unknown backend {name!r}; known: {', '.join(BACKENDS)}")
