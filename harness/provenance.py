"""What every dataset and result records about where it came from."""

from __future__ import annotations

import functools
import platform
import subprocess
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent

CORE_PACKAGES = ("h3dp-bench", "numpy", "zarr", "torch", "diffusers")


@functools.lru_cache(maxsize=1)
def code_sha() -> str:
    """Git commit of this checkout, with '-dirty' when tracked files differ; 'unknown' outside git."""
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True,
                             text=True, check=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO_ROOT,
                               capture_output=True, text=True, check=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return f"{sha}-dirty" if dirty else sha


@functools.lru_cache(maxsize=256)
def changed_since(sha: str, paths: tuple[str, ...]) -> bool | None:
    """Whether any of `paths` (relative to the repository root) differ between commit `sha` and
    this checkout's HEAD; None when git cannot tell (no git, no such commit, code outside git)."""
    commit = sha.removesuffix("-dirty")
    if not paths or commit == "unknown":
        return None
    try:
        subprocess.run(["git", "cat-file", "-e", f"{commit}^{{commit}}"], cwd=REPO_ROOT, capture_output=True,
                       check=True, timeout=10)
        diff = subprocess.run(["git", "diff", "--quiet", commit, "HEAD", "--", *paths], cwd=REPO_ROOT,
                              capture_output=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return {0: False, 1: True}.get(diff.returncode)


def package_versions(names: tuple[str, ...] = CORE_PACKAGES) -> dict[str, str]:
    found = {}
    for name in names:
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = "not installed"
    return found


def environment() -> dict[str, object]:
    return {
        "code_sha": code_sha(),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "packages": package_versions(),
    }
