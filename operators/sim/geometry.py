"""The robot's camera mount (angles and quaternions: operators.common.geometry)."""
from __future__ import annotations

import math

import numpy as np


def camera_pose(x: float, y: float, theta: float, height: float, pitch: float,
                forward: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV camera-to-world (R, t) of a camera on a base at (x, y, theta).

    The camera sits ``forward`` metres ahead of the base centre at ``height``, looks along the
    heading and is pitched down by ``pitch`` radians (x right, y down, z forward).
    """
    c, s = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(pitch), math.sin(pitch)
    z_ax = np.array([c * cp, s * cp, -sp])
    x_ax = np.array([s, -c, 0.0])
    y_ax = np.cross(z_ax, x_ax)
    R = np.stack([x_ax, y_ax, z_ax], axis=1)
    t = np.array([x + forward * c, y + forward * s, height])
    return R, t
