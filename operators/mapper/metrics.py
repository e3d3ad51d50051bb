"""Image metrics for map evaluation: PSNR, SSIM and depth RMSE restricted to a pixel mask."""
from __future__ import annotations

import cv2
import numpy as np


def psnr(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> float:
    """PSNR (dB) over masked pixels of images in [0, 1]."""
    m = mask.astype(bool)
    if not m.any():
        return float("nan")
    mse = float(np.mean((pred[m].astype(np.float64) - gt[m].astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else -10.0 * np.log10(mse)


def ssim(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None, sigma: float = 1.5) -> float:
    """Mean SSIM (Wang et al. 2004; Gaussian window σ = 1.5, 11×11, K1 = 0.01, K2 = 0.03) of
    images in [0, 1], averaged over channels and over the masked pixels of the SSIM map."""
    p = pred.astype(np.float64)
    g = gt.astype(np.float64)
    if p.ndim == 2:
        p, g = p[..., None], g[..., None]
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    blur = lambda x: cv2.GaussianBlur(x, (11, 11), sigma, borderType=cv2.BORDER_REFLECT)  # noqa: E731
    maps = []
    for ch in range(p.shape[-1]):
        x, y = p[..., ch], g[..., ch]
        mx, my = blur(x), blur(y)
        sxx = blur(x * x) - mx * mx
        syy = blur(y * y) - my * my
        sxy = blur(x * y) - mx * my
        maps.append(((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2)))
    s = np.mean(maps, axis=0)
    m = np.ones(s.shape, bool) if mask is None else mask.astype(bool)
    return float(s[m].mean()) if m.any() else float("nan")


def depth_rmse(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> float:
    """RMSE (metres) over masked pixels that also have ground-truth depth."""
    m = mask.astype(bool) & (gt > 0)
    if not m.any():
        return float("nan")
    return float(np.sqrt(np.mean((pred[m].astype(np.float64) - gt[m]) ** 2)))
