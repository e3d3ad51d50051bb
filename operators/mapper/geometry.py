"""Rigid transforms, pose messages and frame preparation for the mapper (numpy / torch)."""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch
from torch import Tensor

from operators.common.camera import PinholeCamera
from operators.common.geometry import matrix_to_quat, quat_to_matrix
from operators.common.images import resize_nearest_centred

from .raster_base import check_camera


def pose_to_matrix(pose) -> np.ndarray:
    """4×4 float64 from an ``operators.msgs.Pose`` (or anything with ``t`` and ``q``)."""
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(pose.q)
    T[:3, 3] = [float(c) for c in pose.t]
    return T


def matrix_to_tq(T: np.ndarray) -> tuple[list[float], list[float]]:
    return [float(c) for c in T[:3, 3]], matrix_to_quat(T[:3, :3])


def invert(T: np.ndarray) -> np.ndarray:
    Ti = np.eye(4)
    R = T[:3, :3]
    Ti[:3, :3] = R.T
    Ti[:3, 3] = -R.T @ T[:3, 3]
    return Ti


def transform(T: np.ndarray | Tensor, x: Tensor) -> Tensor:
    """Apply a 4×4 rigid transform to N×3 points (torch, differentiable in ``x``)."""
    Tt = torch.as_tensor(T, dtype=x.dtype, device=x.device)
    return x @ Tt[:3, :3].T + Tt[:3, 3]


@dataclass
class Keyframe:
    """A frame at working resolution, on the mapping device.

    ``rgb`` H×W×3 in [0, 1], ``depth`` H×W metres (0 where invalid or beyond max depth),
    ``features`` H×W×d or None, ``T_wc`` 4×4 float64 camera-to-world."""

    stamp: int
    rgb: Tensor
    depth: Tensor
    features: Tensor | None
    T_wc: np.ndarray
    cam: PinholeCamera

    @property
    def position(self) -> np.ndarray:
        return self.T_wc[:3, 3].copy()


def make_keyframe(rgb: np.ndarray, depth: np.ndarray, cam: PinholeCamera, T_wc: np.ndarray, *, stamp: int = 0,
                  features: np.ndarray | None = None, width: int | None = None, height: int | None = None,
                  max_depth: float = 5.0, device: str | torch.device = "cpu") -> Keyframe:
    """Downscale a frame to the working resolution (colour by area, depth by nearest sample so
    no depth is invented across edges, features bilinearly from whatever resolution they have)
    and clip depth to ``max_depth``."""
    check_camera(cam)
    H0, W0 = depth.shape[:2]
    if rgb.shape[:2] != (H0, W0):
        raise ValueError(f"rgb {rgb.shape[:2]} and depth {depth.shape[:2]} sizes differ")
    if (cam.width, cam.height) != (W0, H0):
        raise ValueError(f"intrinsics are {cam.width}x{cam.height}, images {W0}x{H0}")
    W, H = width or W0, height or H0
    if (W, H) != (W0, H0):
        rgb = cv2.resize(np.ascontiguousarray(rgb), (W, H), interpolation=cv2.INTER_AREA)
        depth = resize_depth(np.asarray(depth, np.float32), W, H)
        cam = cam.scaled(W, H)
    d = torch.as_tensor(np.array(depth, np.float32), device=device)
    d = torch.where(torch.isfinite(d) & (d > 0) & (d <= max_depth), d, torch.zeros_like(d))
    c = torch.as_tensor(np.array(rgb, np.float32) / 255.0, device=device)
    f = None
    if features is not None:
        ft = torch.as_tensor(np.asarray(features, np.float32), device=device)
        if ft.ndim != 3:
            raise ValueError(f"features must be H'×W'×d, got {tuple(ft.shape)}")
        if ft.shape[:2] != (H, W):
            ft = torch.nn.functional.interpolate(ft.permute(2, 0, 1)[None], size=(H, W), mode="bilinear",
                                                 align_corners=False)[0].permute(1, 2, 0)
        f = ft.contiguous()
    return Keyframe(stamp, c, d, f, np.asarray(T_wc, np.float64), cam)


def backproject(kf: Keyframe, mask: Tensor) -> tuple[Tensor, Tensor]:
    """World points (M×3) and their pixel indices (M, flat) for pixels where ``mask`` holds."""
    v, u = torch.nonzero(mask, as_tuple=True)
    z = kf.depth[v, u]
    cam = kf.cam
    pc = torch.stack([(u.to(z.dtype) - cam.cx) / cam.fx * z, (v.to(z.dtype) - cam.cy) / cam.fy * z, z], 1)
    return transform(kf.T_wc, pc), v * cam.width + u


def resize_depth(depth: np.ndarray, width: int, height: int) -> np.ndarray:
    """Downscale depth without inventing values across edges: for an integer factor, the median
    of each block's valid samples (the majority surface wins, 0 if none are valid); otherwise
    the source pixel under each target pixel's centre."""
    h0, w0 = depth.shape
    fy, fx = h0 / height, w0 / width
    if fx == fy and fx == int(fx) and fx > 1:
        f = int(fx)
        blocks = depth[:height * f, :width * f].reshape(height, f, width, f).transpose(0, 2, 1, 3).reshape(height, width, f * f)
        b = np.where(blocks > 0, blocks, np.nan)
        with np.errstate(all="ignore"):
            import warnings
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                med = np.nanmedian(b, axis=2)
        return np.nan_to_num(med, nan=0.0).astype(np.float32)
    return resize_nearest_centred(depth, width, height)
