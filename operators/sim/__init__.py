"""Simulated worlds and the sim operator: MuJoCo world generation, rendering, ground truth.

Importing this package picks a headless OpenGL backend for MuJoCo when none is chosen
(``MUJOCO_GL``): EGL when libEGL is present (Mesa llvmpipe on CPU), else OSMesa. It has to
happen before ``mujoco`` is first imported, which is why it lives here.
"""
from __future__ import annotations

import ctypes.util
import os


def _pick_gl_backend() -> None:
    if os.environ.get("MUJOCO_GL"):
        return
    if ctypes.util.find_library("EGL"):
        os.environ["MUJOCO_GL"] = "egl"
    elif ctypes.util.find_library("OSMesa"):
        os.environ["MUJOCO_GL"] = "osmesa"
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")


_pick_gl_backend()
