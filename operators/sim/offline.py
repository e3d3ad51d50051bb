"""The sim offline: labelled frames of generated worlds, for the code that makes data sets.

For data-set and evaluation code only — never for the robot. Like
:mod:`operators.sim.groundtruth`, this is a declared interface of the sim: code outside
``operators/sim`` that renders frames itself (the learned encoder's training and evaluation
frames, ``operators/encoder/learned/dataset.py`` and ``poses.py``, used by
``tools/train_encoder.py`` and ``tools/eval_segmentation.py``; the README's montage,
``tools/make_montage.py``) imports the sim through it, never through the sim's other modules. The frames carry privileged labels (class and
instance ids), which a running graph only sees through the sim operator's ``rgbd`` output.

- :func:`generate`: the world of a kind, seed and scale (the one the sim operator builds);
- :func:`camera_pose`: a camera on the base (height, downward pitch, forward offset), as the
  sim mounts it;
- :class:`Renderer`: RGB, depth and labels of a world from a camera pose (a context manager);
- :data:`CLASSES`: the class names the labels index;
- :class:`SimConfig`: the simulated robot's settings (image size, field of view, depth range,
  the camera mount's height, pitch and forward offset), for frames rendered as the robot sees them.
"""

from __future__ import annotations

from typing import Any

from .classes import CLASSES
from .core import SimConfig
from .geometry import camera_pose
from .world import generate

__all__ = ["CLASSES", "SimConfig", "camera_pose", "generate"]  # and Renderer, loaded on first use (below)


def __getattr__(name: str) -> Any:
    # the renderer loads mujoco and picks a GL backend: only for code that asks for it (the
    # class table and the worlds are wanted without rendering, e.g. when frames come from a cache)
    if name == "Renderer":
        from .render import Renderer

        return Renderer
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
