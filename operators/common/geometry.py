"""Small geometry helpers shared by the operators: rotations as quaternions (x, y, z, w), angle
wrapping and planar poses (the pinhole camera model is :mod:`operators.common.camera`)."""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Angle(s) wrapped into [-π, π): a float for a scalar, an array for an array."""
    if np.ndim(a) == 0 and not isinstance(a, np.ndarray):
        return (float(a) + math.pi) % (2.0 * math.pi) - math.pi
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


def planar_pose(msg) -> np.ndarray:
    """(x, y, theta) of a planar pose message (an ``Odometry``: the robot's estimate, never the
    simulator's true pose) as a float64 array, the form the planners compute with."""
    return np.array([msg.x, msg.y, msg.theta], np.float64)


def yaw_quat(theta: float) -> list[float]:
    """Quaternion of a rotation by ``theta`` about +z."""
    return [0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2)]


def quat_to_matrix(q: Sequence[float]) -> np.ndarray:
    """3×3 rotation of a quaternion (x, y, z, w); normalised first."""
    x, y, z, w = (float(c) for c in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n < 1e-12:
        raise ValueError(f"zero quaternion {list(q)}")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(R: np.ndarray) -> list[float]:
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix (Shepperd's method: stable
    for every rotation)."""
    R = np.asarray(R, np.float64)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s]
    q = np.asarray(q) / np.linalg.norm(q)
    return [float(c) for c in (-q if q[3] < 0 else q)]
