"""One directory per run (suite/task/policy/budget/seed_K) with its record and logs.

    run.json         config, config hash, code SHA, package versions, dataset hash, seed, budget,
                     timings, status (running | complete | failed) and the error of a failed run
    eval.jsonl       one line per evaluation during training (epoch, success rate, per-episode seeds)
    train.jsonl      one line per epoch (loss, lr, seconds)
    checkpoints/latest.pt
    videos/*.mp4

Every file is written atomically (temp file, then rename), so a crash leaves the previous version.
"""

from __future__ import annotations

import json
import os
import tempfile
import traceback
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from harness.errors import HarnessError


def write_json_atomic(path: Path, value: Any) -> None:
    write_text_atomic(path, json.dumps(value, indent=2, sort_keys=True) + "\n")


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """`write(tmp)` into a temporary file beside `path` (same suffix, so writers that infer the
    format from it work), then rename it over `path`: readers see the old file or the new one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text_atomic(path: Path, text: str) -> None:
    write_atomic(path, lambda tmp: tmp.write_text(text))


def write_jsonl_atomic(path: Path, rows: list[dict[str, Any]]) -> None:
    write_text_atomic(path, "".join(json.dumps(row, sort_keys=True) + "\n" for row in rows))


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


class RunDir:
    def __init__(self, root: Path, suite: str, task: str, policy: str, budget: str, seed: int):
        self.path = Path(root) / suite / task / policy / budget / f"seed_{seed}"
        self.record_path = self.path / "run.json"
        self.eval_log = self.path / "eval.jsonl"
        self.train_log = self.path / "train.jsonl"
        self.checkpoint = self.path / "checkpoints" / "latest.pt"
        self.videos = self.path / "videos"

    def record(self) -> dict[str, Any] | None:
        if not self.record_path.exists():
            return None
        try:
            return json.loads(self.record_path.read_text())
        except json.JSONDecodeError as exc:
            raise HarnessError(f"{self.record_path} is corrupt ({exc}); move it away to re-run") from exc

    def is_complete(self, config_hash: str) -> bool:
        record = self.record()
        if record is None or record.get("status") != "complete":
            return False
        if record.get("config_hash") != config_hash:
            raise HarnessError(
                f"{self.path} holds a completed run with another config (hash {record.get('config_hash')}, "
                f"now {config_hash}); use another --out or remove it")
        return True

    def write_record(self, record: dict[str, Any]) -> None:
        write_json_atomic(self.record_path, {**record, "updated": now()})

    def mark_failed(self, record: dict[str, Any], exc: BaseException) -> None:
        self.write_record({**record, "status": "failed", "error": f"{exc.__class__.__name__}: {exc}",
                           "traceback": traceback.format_exc(limit=20)})
