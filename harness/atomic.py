"""Atomic file writes (a temp file beside the target, then a rename) and the clean-up of temp files
that killed processes left behind.

Every file the harness writes goes through `write_atomic`, so a crash leaves the previous version
and readers see the old file or the new one, never half of one. Temp names carry the writer's host
and pid (`.<name>.<host>.<pid>.<random>.tmp<suffix>`), so a later run can tell whose writer died.
Results keep the user's umask (mkstemp alone would leave them at 0600).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import tempfile
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

HOST = re.sub(r"[^A-Za-z0-9-]", "-", socket.gethostname()) or "host"
_UMASK = os.umask(0)
os.umask(_UMASK)
# `.<name>.<host>.<pid>.<anything>.tmp<suffix>` (files) and `.<name>.<host>.<pid>.tmp` (directories)
_TEMP = re.compile(r"^\..+\.(?P<host>[A-Za-z0-9-]+)\.(?P<pid>\d+)\.(?:.*\.)?tmp(?:\.[^.]*)?$")


def temp_prefix(path: Path) -> str:
    return f".{Path(path).name}.{HOST}.{os.getpid()}."


def _temp_beside(path: Path) -> Path:
    """An empty temp file beside `path`, with its suffix (writers that infer the format from it work)
    and the user's umask."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=temp_prefix(path), suffix=f".tmp{path.suffix}")
    os.close(fd)
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return Path(tmp)


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """`write(tmp)` into a temporary file beside `path`, then rename it over `path`."""
    write_atomic_together({Path(path): write})


def write_atomic_together(files: dict[Path, Callable[[Path], None]]) -> None:
    """Each `write(tmp)` into a temp file beside its path first, then all renamed over their paths back
    to back: files that describe one another (an agent and its statistics) are not left half old, half
    new by a failed writer, and a kill between the renames is the only window."""
    temps: dict[Path, Path] = {}
    try:
        for path, write in files.items():
            temps[Path(path)] = _temp_beside(Path(path))
            write(temps[Path(path)])
        for path, tmp in temps.items():
            os.replace(tmp, path)
    finally:
        for tmp in temps.values():
            tmp.unlink(missing_ok=True)  # renamed ones are gone already


def write_text_atomic(path: Path, text: str) -> None:
    write_atomic(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def json_writer(value: Any) -> Callable[[Path], None]:
    """A writer (for write_atomic / write_atomic_together) of `value` as the harness writes JSON:
    indented, keys sorted, one trailing newline, UTF-8."""
    return lambda tmp: tmp.write_text(json.dumps(value, indent=2, sort_keys=True) + "\n", encoding="utf-8")


def write_json_atomic(path: Path, value: Any) -> None:
    write_atomic(path, json_writer(value))


def write_jsonl_atomic(path: Path, rows: list[dict[str, Any]]) -> None:
    write_text_atomic(path, "".join(json.dumps(row, sort_keys=True) + "\n" for row in rows))


def ensure_output_dir(path: Path, what: str) -> Path:
    """Create an output folder up front, or one `HarnessError` saying why it cannot be one."""
    from harness.errors import HarnessError

    path = Path(path)
    if path.exists() and not path.is_dir():
        raise HarnessError(f"{what} {path} is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise HarnessError(f"{what} {path} cannot be created ({exc.strerror})") from exc
    if not os.access(path, os.W_OK | os.X_OK):
        raise HarnessError(f"{what} {path} is not writable")
    return path


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, owned by someone else
        return True
    return True


def remove_stale_temps(root: Path) -> list[Path]:
    """Delete temp files and folders under `root` whose writer on this host is dead; returns them.
    Temps of other hosts (a shared filesystem) and of live processes are left alone."""
    removed = []
    root = Path(root)
    if not root.is_dir():
        return removed
    for path in sorted(root.rglob(".*"), key=lambda p: len(p.parts), reverse=True):
        match = _TEMP.match(path.name)
        if match is None or match["host"] != HOST or pid_alive(int(match["pid"])):
            continue
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
        removed.append(path)
    return removed


def now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")
