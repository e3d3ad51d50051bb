"""The pinhole camera model shared by the sim, the sources and the planner's depth guard: OpenCV
convention (x right, y down, z forward, depth is z), pixel centres at integer u, v.  The wire
form is ``operators.msgs.Intrinsics`` (:meth:`PinholeCamera.of` reads it, :meth:`msg` writes it)."""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np


@dataclass(frozen=True)
class PinholeCamera:
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @classmethod
    def from_fovy(cls, width: int, height: int, fovy_deg: float) -> PinholeCamera:
        """Square pixels with this vertical field of view, principal point at the image centre
        (MuJoCo's camera)."""
        f = (height / 2.0) / math.tan(math.radians(fovy_deg) / 2.0)
        return cls(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height)

    @classmethod
    def of(cls, intr: Any) -> PinholeCamera:
        """From anything with fx, fy, cx, cy, width, height (an ``Intrinsics`` message)."""
        return cls(float(intr.fx), float(intr.fy), float(intr.cx), float(intr.cy), int(intr.width), int(intr.height))

    def msg(self) -> Any:
        """The ``operators.msgs.Intrinsics`` message of this camera."""
        from operators.msgs import Intrinsics

        return Intrinsics(fx=self.fx, fy=self.fy, cx=self.cx, cy=self.cy, width=self.width, height=self.height)

    @property
    def hfov(self) -> float:
        return 2.0 * math.atan((self.width / 2.0) / self.fx)

    def scaled(self, width: int, height: int) -> PinholeCamera:
        """The same camera at another resolution (pixel-centre preserving)."""
        sx, sy = width / self.width, height / self.height
        return PinholeCamera(self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5,
                             (self.cy + 0.5) * sy - 0.5, int(width), int(height))

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], np.float64)

    def backproject(self, depth: np.ndarray, T_wc: np.ndarray, stride: int = 1,
                    max_range: float | None = None) -> np.ndarray:
        """World points (M×3) of the valid depth pixels of this camera (``T_wc`` 4×4)."""
        T = np.asarray(T_wc)
        return backproject(depth, self.fx, self.fy, self.cx, self.cy, T[:3, :3], T[:3, 3], stride, max_range)


def opencv_convention(cam: PinholeCamera, T_wc: np.ndarray) -> tuple[PinholeCamera, np.ndarray]:
    """Positive focals and the matching camera-to-world pose: a negative focal (ICL-NUIM's fy)
    mirrors an image axis, which the flipped pose undoes.  ValueError for a zero focal."""
    sx, sy = (1.0 if cam.fx > 0 else -1.0), (1.0 if cam.fy > 0 else -1.0)
    if cam.fx == 0 or cam.fy == 0:
        raise ValueError(f"zero focal length in {cam}")
    if sx > 0 and sy > 0:
        return cam, T_wc
    S = np.diag([sx, sy, 1.0, 1.0])
    T = T_wc @ S if sx * sy > 0 else S @ T_wc @ S
    return replace(cam, fx=abs(cam.fx), fy=abs(cam.fy)), T


def backproject(depth: np.ndarray, fx: float, fy: float, cx: float, cy: float, R_wc: np.ndarray,
                t_wc: np.ndarray, stride: int = 1, max_range: float | None = None) -> np.ndarray:
    """World points (M×3) of every ``stride``-th pixel with depth > 0 (and, with ``max_range``,
    finite and <= max_range); depth is z along the optical axis; ``R_wc``, ``t_wc``: camera to world."""
    d = np.asarray(depth)[::stride, ::stride]
    ok = d > 0
    if max_range is not None:
        ok &= (d <= max_range) & np.isfinite(d)
    v, u = np.nonzero(ok)
    z = d[v, u].astype(np.float64)
    u = u * stride
    v = v * stride
    pc = np.stack([(u - cx) / fx * z, (v - cy) / fy * z, z], 1)
    return pc @ np.asarray(R_wc, np.float64).T + np.asarray(t_wc, np.float64)
