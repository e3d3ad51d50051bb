"""The ``gsplat`` backend of :func:`operators.mapper.raster.rasterize` (CUDA only).

Camera-frame isotropic Gaussians are handed to ``gsplat.rasterization`` with an identity view
matrix, unit quaternions and equal scales; our channels (colour, depth, features, ...) go in
as its N×C "colors" with no spherical harmonics. gsplat projects the 3-D covariance with the
full perspective Jacobian and adds a 0.3 px low-pass (``eps2d``), so away from the image centre
its footprints are slightly anisotropic where ours are round: the two agree to a tolerance
(see tests/mapper/test_mapper_gsplat_parity.py), not bit for bit.
"""
from __future__ import annotations

import torch
from torch import Tensor

from operators.common.camera import PinholeCamera

from .raster_base import MAX_ALPHA, Raster, check_camera


def gsplat_available() -> bool:
    if not torch.cuda.is_available():
        return False
    try:
        import gsplat  # noqa: F401
    except ImportError:
        return False
    return True


def rasterize_gsplat(means_cam: Tensor, sigma: Tensor, opacity: Tensor, channels: Tensor, cam: PinholeCamera, *,
                     tile: int = 16, near: float = 0.05) -> Raster:
    if means_cam.device.type != "cuda":
        raise RuntimeError("the gsplat backend needs CUDA tensors (use backend='torch' on CPU)")
    try:
        from gsplat import rasterization
    except ImportError as e:
        raise RuntimeError("the gsplat backend needs the 'gsplat' package (pip install gsplat)") from e
    check_camera(cam)
    n = means_cam.shape[0]
    dev = means_cam.device
    quats = torch.zeros(n, 4, device=dev, dtype=means_cam.dtype)
    quats[:, 0] = 1.0                                       # gsplat quaternions are w, x, y, z
    scales = sigma[:, None].expand(n, 3)
    K = torch.as_tensor(cam.matrix(), dtype=torch.float32, device=dev)[None]
    view = torch.eye(4, device=dev, dtype=means_cam.dtype)[None]
    img, alpha, meta = rasterization(means_cam, quats, scales, opacity.clamp(max=MAX_ALPHA), channels, view, K,
                                     cam.width, cam.height, near_plane=near, tile_size=max(1, int(tile)),
                                     render_mode="RGB", packed=False, rasterize_mode="classic")
    radii = meta.get("radii") if isinstance(meta, dict) else None
    stats = {"visible": int((radii.reshape(-1, n, radii.shape[-1] if radii.ndim == 3 else 1) > 0).any(-1).any(0).sum())
             if radii is not None else -1}
    return Raster(img[0], alpha[0, ..., 0], stats)
