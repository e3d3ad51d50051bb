"""Small image helpers shared by the sources, the mapper and the viewer."""
from __future__ import annotations

import numpy as np


def resize_nearest_centred(img: np.ndarray, width: int, height: int) -> np.ndarray:
    """Nearest-sample resize that takes the source pixel under each target pixel's centre
    (cv2's INTER_NEAREST takes the top-left one, shifting depth against area-averaged colour)."""
    h0, w0 = img.shape[:2]
    rows = np.minimum(np.floor((np.arange(height) + 0.5) * (h0 / height)).astype(np.int64), h0 - 1)
    cols = np.minimum(np.floor((np.arange(width) + 0.5) * (w0 / width)).astype(np.int64), w0 - 1)
    return np.ascontiguousarray(img[rows[:, None], cols[None, :]])
