"""Experiment loggers, an explicit choice (`--logger none|tensorboard|wandb`): the run directory's
JSON Lines logs are always written; a logger mirrors the numeric metrics to a dashboard.

wandb runs offline (files under the run directory) unless WANDB_MODE says otherwise, so a run never
uploads anything by surprise.
"""

from __future__ import annotations

import os
import tempfile
import threading
from pathlib import Path
from typing import Any

from harness.errors import HarnessError

LOGGERS = ("none", "tensorboard", "wandb")


class NoLogger:
    def log(self, metrics: dict[str, Any], step: int) -> None:
        pass

    def close(self) -> None:
        pass


def _quiet_tensorboard_thread(args) -> None:
    """threading.excepthook less TensorBoard's writer thread: the error that stops it (a full disk) is
    raised again in the training thread at its next write, which makes it one `error:` line; the
    thread's own traceback would print dozens of lines before it."""
    if type(args.thread).__name__ != "_AsyncWriterThread":
        _PREVIOUS_EXCEPTHOOK(args)


_PREVIOUS_EXCEPTHOOK = threading.excepthook


class TensorBoardLogger(NoLogger):
    def __init__(self, directory):
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError as exc:
            raise HarnessError("--logger tensorboard needs the tensorboard package: "
                               "pip install -e '.[tensorboard]'") from exc
        self.directory = Path(directory)
        # The event file is opened by TensorBoard's thread at its first write: a folder that takes no file
        # is found here, before training starts.
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            tempfile.TemporaryFile(dir=self.directory).close()
        except OSError as exc:
            raise HarnessError(f"--logger tensorboard: {self.directory} takes no file ({exc.strerror or exc})") \
                from exc
        threading.excepthook = _quiet_tensorboard_thread
        self.writer = SummaryWriter(str(directory))

    def _writing(self, write) -> None:
        try:
            write()
        except Exception as exc:  # noqa: BLE001 - its thread's error (OSError, or TensorBoard's own) comes back here
            raise HarnessError(f"--logger tensorboard: cannot write to {self.directory} ({exc})") from exc

    def log(self, metrics: dict[str, Any], step: int) -> None:
        for key, value in _numeric(metrics).items():
            self._writing(lambda key=key, value=value: self.writer.add_scalar(key, value, step))

    def close(self) -> None:
        self._writing(self.writer.close)


class WandbLogger(NoLogger):
    def __init__(self, directory, name: str, config: dict[str, Any]):
        try:
            import wandb
        except ImportError as exc:
            raise HarnessError("--logger wandb needs the wandb package: pip install -e '.[wandb]'") from exc
        directory.mkdir(parents=True, exist_ok=True)
        self.run = wandb.init(project=os.environ.get("WANDB_PROJECT", "h3dp-bench"), name=name, config=config,
                              dir=str(directory), mode=os.environ.get("WANDB_MODE", "offline"), resume="allow")

    def log(self, metrics: dict[str, Any], step: int) -> None:
        self.run.log(_numeric(metrics), step=step)

    def close(self) -> None:
        self.run.finish()


def open_logger(kind: str, run_dir, name: str, config: dict[str, Any]):
    if kind == "none":
        return NoLogger()
    if kind == "tensorboard":
        return TensorBoardLogger(run_dir.tensorboard)
    if kind == "wandb":
        return WandbLogger(run_dir.path / "wandb", name, config)
    raise HarnessError(f"unknown logger {kind!r}; known: {', '.join(LOGGERS)}")


def _numeric(metrics: dict[str, Any]) -> dict[str, float]:
    return {k: float(v) for k, v in metrics.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
