"""Experiment loggers, an explicit choice (`--logger none|tensorboard|wandb`): the run directory's
JSON Lines logs are always written; a logger mirrors the numeric metrics to a dashboard.

wandb runs offline (files under the run directory) unless WANDB_MODE says otherwise, so a run never
uploads anything by surprise.
"""

from __future__ import annotations

import os
from typing import Any

from harness.errors import HarnessError

LOGGERS = ("none", "tensorboard", "wandb")


class NoLogger:
    def log(self, metrics: dict[str, Any], step: int) -> None:
        pass

    def close(self) -> None:
        pass


class TensorBoardLogger(NoLogger):
    def __init__(self, directory):
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError as exc:
            raise HarnessError("--logger tensorboard needs the tensorboard package: "
                               "pip install -e '.[tensorboard]'") from exc
        self.writer = SummaryWriter(str(directory))

    def log(self, metrics: dict[str, Any], step: int) -> None:
        for key, value in _numeric(metrics).items():
            self.writer.add_scalar(key, value, step)

    def close(self) -> None:
        self.writer.close()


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
