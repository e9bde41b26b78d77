"""`harness doctor`: which pieces of the stack work here, and exactly what to install if not."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from importlib.metadata import PackageNotFoundError, version

from harness import gl

# Renders one RGB-D frame of a suite's task in a fresh interpreter (the GL backend is fixed
# at MuJoCo's first import, so each backend needs its own process).
_PROBE = """
import json, sys, time
from harness import registry
suite = registry.get("suites", sys.argv[1])()
t = time.perf_counter()
env = suite.make_env(sys.argv[2], image_size=(64, 64))
obs = env.reset(0)
depth = obs["depth"]
print(json.dumps({"rgb_shape": list(obs["rgb"].shape), "depth_min_m": float(depth[depth > 0].min()),
                  "depth_max_m": float(depth.max()), "seconds": time.perf_counter() - t}))
"""
# One task per suite whose frame the doctor renders; a suite is probed when its package is installed.
PROBE_TASKS = {"metaworld": ("metaworld", "reach"), "robosuite": ("robosuite", "lift"),
               "adroit": ("gymnasium-robotics", "door"), "maniskill": ("mani-skill", "PickCube")}
# What to install when a suite's frame fails to render (MuJoCo suites: their extra; ManiSkill: Vulkan too).
FIX_HINTS = {"maniskill": "EXTRAS=...,maniskill bash scripts/setup.sh installs libvulkan1 and a Mesa newer than 22.3 "
                          "(Debian bookworm: from bookworm-backports) with its extra"}

PACKAGES = ("numpy", "zarr", "torch", "diffusers", "mujoco", "metaworld", "gymnasium", "mani-skill",
            "robosuite", "gymnasium-robotics", "stable-baselines3", "ray")


def probe_backend(backend: str, suite: str = "metaworld", timeout: float = 120.0) -> tuple[bool, str]:
    env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE, suite, PROBE_TASKS[suite][1]], env=env,
                              capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return False, f"timed out after {timeout:.0f} s"
    if proc.returncode == 0:
        result = json.loads(proc.stdout.strip().splitlines()[-1])
        return True, (f"rendered {result['rgb_shape']} RGB-D, depth {result['depth_min_m']:.2f}-"
                      f"{result['depth_max_m']:.2f} m, {result['seconds']:.1f} s")
    last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
    return False, last


def run_doctor(print_fn=print) -> int:
    print_fn(f"python {sys.version.split()[0]} at {sys.executable}")
    for name in PACKAGES:
        try:
            print_fn(f"  {name:20s} {version(name)}")
        except PackageNotFoundError:
            print_fn(f"  {name:20s} not installed")
    try:
        version("metaworld")
    except PackageNotFoundError:
        print_fn("FAIL: Meta-World is not installed: pip install -e '.[metaworld]'")
        return 1
    effective = os.environ.get("MUJOCO_GL", "egl")  # the harness defaults to EGL
    working = []
    for backend in gl.BACKENDS:
        ok, detail = probe_backend(backend)
        print_fn(f"GL backend {backend:7s} {'ok  ' if ok else 'FAIL'} {detail}")
        if ok:
            working.append(backend)
        else:
            print_fn(f"  to fix: {gl.INSTALL_HINT[backend]}")
    for tool, use in (("pdflatex", "compiling the report's tables.tex"), ("pdftoppm", "rendering its pages")):
        found = shutil.which(tool)
        print_fn(f"optional {tool:9s} {found or 'not found'} ({use}; apt: texlive-latex-recommended, poppler-utils)")
    if not working:
        print_fn("FAIL: no headless GL backend renders; install the packages named above")
        return 1
    if effective not in working:
        print_fn(f"FAIL: MUJOCO_GL={effective} does not render here; export MUJOCO_GL={working[0]}")
        return 1
    for suite, (package, task) in PROBE_TASKS.items():
        if suite == "metaworld":
            continue  # probed above, on every backend
        try:
            version(package)
        except PackageNotFoundError:
            print_fn(f"suite {suite:9s} not installed (pip install -e '.[{suite}]')")
            continue
        ok, detail = probe_backend(effective, suite)
        print_fn(f"suite {suite:9s} {'ok  ' if ok else 'FAIL'} {task}: {detail}")
        if not ok:
            hint = FIX_HINTS.get(suite, f"reinstall its extra: pip install -e '.[{suite}]'")
            print_fn(f"FAIL: {suite} does not render with MUJOCO_GL={effective}; {hint}")
            return 1
    print_fn(f"ok: rendering works with MUJOCO_GL={effective}")
    return 0
