"""What every dataset and result records about where it came from."""

from __future__ import annotations

import functools
import hashlib
import os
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


@functools.lru_cache(maxsize=64)
def source_files(module: str) -> tuple[str, ...]:
    """The files of this checkout that `module` runs, relative to the repository root: its own
    file and every module of this repository it imports, transitively (read from the source, not
    imported, so torch need not load). Empty for a module from outside the repository."""
    import ast

    def path_of(name: str) -> Path | None:
        base = REPO_ROOT.joinpath(*name.split("."))
        for candidate in (base.with_suffix(".py"), base / "__init__.py"):
            if candidate.is_file():
                return candidate
        return None

    found: set[Path] = set()
    pending = [module]
    while pending:
        name = pending.pop()
        path = path_of(name)
        if path is None or path in found:
            continue
        found.add(path)
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                pending += [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
            elif isinstance(node, ast.Import):
                pending += [alias.name for alias in node.names]
    return tuple(sorted(str(p.relative_to(REPO_ROOT)) for p in found if p.name != "__init__.py" or p.stat().st_size))


@functools.lru_cache(maxsize=64)
def source_hash(files: tuple[str, ...]) -> str:
    """sha256 over the paths and contents of source files (relative to the repository root): what
    a run records of its policy's code, so a later report can tell whether that code changed. Read
    once per process, as the modules a process runs are imported once."""
    digest = hashlib.sha256()
    for name in files:
        digest.update(name.encode() + b"\0" + (REPO_ROOT / name).read_bytes() + b"\0")
    return digest.hexdigest()


@functools.lru_cache(maxsize=256)
def source_hash_at(sha: str, files: tuple[str, ...]) -> str | None:
    """`source_hash` of `files` as they were at commit `sha` (git), for a record older than the
    recorded hash; None when git cannot tell (no git, an unknown commit, a file it lacked)."""
    digest = hashlib.sha256()
    try:
        for name in files:
            shown = subprocess.run(["git", "show", f"{sha}:{name}"], cwd=REPO_ROOT, capture_output=True, timeout=30)
            if shown.returncode != 0:
                return None
            digest.update(name.encode() + b"\0" + shown.stdout + b"\0")
    except (OSError, subprocess.SubprocessError):
        return None
    return digest.hexdigest()


@functools.lru_cache(maxsize=256)
def code_status(sha: str, paths: tuple[str, ...]) -> str:
    """How a result's code relates to this checkout, for the files in `paths`: "current" (they are
    the same at commit `sha` and HEAD), "older" (they differ), "uncommitted" (it ran on a tree with
    uncommitted changes), "unknown" (git cannot tell: no git, a commit not in this history, no files)."""
    if sha.endswith("-dirty"):
        return "uncommitted"
    if not paths or sha == "unknown":
        return "unknown"
    try:
        subprocess.run(["git", "cat-file", "-e", f"{sha}^{{commit}}"], cwd=REPO_ROOT, capture_output=True,
                       check=True, timeout=10)
        diff = subprocess.run(["git", "diff", "--quiet", sha, "HEAD", "--", *paths], cwd=REPO_ROOT,
                              capture_output=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return {0: "current", 1: "older"}.get(diff.returncode, "unknown")


def package_versions(names: tuple[str, ...] = CORE_PACKAGES) -> dict[str, str]:
    found = {}
    for name in names:
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = "not installed"
    return found


@functools.lru_cache(maxsize=1)
def cpu() -> str:
    """The CPU model, a digest of its feature flags and the core count. The same code, packages and
    seed gave Meta-World demo stores of different hashes on two hosts of this machine kind
    (results/runs/README.md). MuJoCo renders here through Mesa's llvmpipe, which compiles its
    rasteriser for the CPU at hand: recorded so that such a difference can be traced."""
    model, flags = platform.processor() or "unknown", ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name":
                model = value.strip()
            elif key.strip() in ("flags", "Features") and not flags:
                flags = " ".join(sorted(value.split()))
    except OSError:
        pass
    digest = hashlib.sha256(flags.encode()).hexdigest()[:12] if flags else "unknown"
    return f"{model}, flags {digest}, {os.cpu_count()} cpus"


def environment() -> dict[str, object]:
    return {
        "code_sha": code_sha(),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpu": cpu(),
        "packages": package_versions(),
    }


def file_sha256(path: Path) -> str:
    """sha256 of one file's bytes (an imported demonstration file, recorded with the store it fills)."""
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
