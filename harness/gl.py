"""Headless OpenGL backend selection for MuJoCo.

MuJoCo reads MUJOCO_GL when it is first imported; without it, it tries GLFW and fails on a
machine with no display. We default to EGL (Mesa's software EGL works without a GPU) and leave
an explicit user choice alone. `harness doctor` probes each backend in a subprocess.
"""

from __future__ import annotations

import os

BACKENDS = ("egl", "osmesa")

INSTALL_HINT = {
    "egl": "apt-get install -y libegl1 libegl-mesa0 libgl1-mesa-dri libgles2",
    "osmesa": "apt-get install -y libosmesa6",
}


def ensure_backend() -> str:
    os.environ.setdefault("MUJOCO_GL", "egl")
    if os.environ["MUJOCO_GL"] in BACKENDS:
        # PyOpenGL must agree with MuJoCo's context type.
        os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
    return os.environ["MUJOCO_GL"]
