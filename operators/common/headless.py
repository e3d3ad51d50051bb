"""The environment of a process that runs without a display or a network, as ``./run.sh`` sets it
up for its commands: the tools call :func:`headless_offline` before they import MuJoCo, PyOpenGL
or torch (the settings are read when those load)."""
from __future__ import annotations

import os
from collections.abc import MutableMapping


def headless_offline(env: MutableMapping[str, str] | None = None, *,
                     passive_omp: bool = False) -> MutableMapping[str, str]:
    """Set in ``env`` (default ``os.environ``) what is not set there already: MuJoCo on EGL
    (``MUJOCO_GL``) with PyOpenGL on the same platform, the Hugging Face hub and transformers
    offline (weights come from local files only); with ``passive_omp``, OpenMP threads that sleep
    while they wait (spinning ones make torch ~10x slower on a loaded 2-core machine). Returns ``env``."""
    env = os.environ if env is None else env
    env.setdefault("MUJOCO_GL", "egl")
    env.setdefault("PYOPENGL_PLATFORM", env["MUJOCO_GL"])
    env.setdefault("HF_HUB_OFFLINE", "1")
    env.setdefault("TRANSFORMERS_OFFLINE", "1")
    if passive_omp:
        env.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    return env
