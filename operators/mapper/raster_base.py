"""What every rasteriser backend shares (:mod:`.raster` for torch and dense, :mod:`.raster_gsplat`):
the result type, the alpha clamp, the camera check and the projection of Gaussians to pixels.
Kept apart so the gsplat and native backends and the dispatcher in :mod:`.raster` import it
instead of each other.

The camera is the shared pinhole model :class:`operators.common.camera.PinholeCamera`; the
rasteriser needs it in the OpenCV convention (positive focals; a dataset with a negative focal is
converted with :func:`operators.common.camera.opencv_convention` first)."""
from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor

from operators.common.camera import PinholeCamera

MAX_ALPHA = 0.99


@dataclass
class Raster:
    """Output of :func:`operators.mapper.raster.rasterize`: ``image`` H×W×C composited channels,
    ``alpha`` H×W silhouette."""

    image: Tensor
    alpha: Tensor
    stats: dict
    median: Tensor | None = None   # H×W channel ``median_of`` of the Gaussian where T falls below 0.5


def project(means_cam: Tensor, sigma: Tensor, cam: PinholeCamera, near: float = 0.05) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Pixel centre (u, v), pixel-space std and depth of camera-frame Gaussians (differentiable)."""
    z = means_cam[:, 2]
    inv_z = 1.0 / z.clamp(min=near)
    u = cam.fx * means_cam[:, 0] * inv_z + cam.cx
    v = cam.fy * means_cam[:, 1] * inv_z + cam.cy
    s = focal(cam) * sigma * inv_z
    return u, v, s, z


def check_camera(cam: PinholeCamera) -> PinholeCamera:
    """``cam`` if the rasteriser can render with it (positive focals and image size), else ValueError."""
    if cam.fx <= 0 or cam.fy <= 0:
        raise ValueError(f"focal lengths must be positive (got fx={cam.fx}, fy={cam.fy}); "
                         "convert negative-focal datasets to the OpenCV convention first")
    if cam.width <= 0 or cam.height <= 0:
        raise ValueError(f"bad image size {cam.width}x{cam.height}")
    return cam


def focal(cam: PinholeCamera) -> float:
    """The one focal length of an isotropic footprint: the mean of fx and fy (pixels per metre at z = 1)."""
    return 0.5 * (cam.fx + cam.fy)
