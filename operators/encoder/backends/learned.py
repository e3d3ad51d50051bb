"""``learned``: our compact dense network (``operators.encoder.learned``), trained on rendered
sim frames, RGB-D in, one language feature per 4×4 pixel cell out, in MiniLM's 384-d space
through the project's 24-d PCA basis. Task prompts are embedded by the same MiniLM model as for
``sim-labels``, so the two are interchangeable downstream. It sees pixels only: no labels.

The weights (``weights``, default the shipped ``data/learned_encoder.npz``) are checked at
start-up: a missing, corrupt or other-sized file is an error naming the file and what was
expected, never a fall-back. A frame it cannot take (not H×W×3 uint8, depth of another size,
an aspect ratio other than the training frames') raises :class:`FrameError`; the encoder node
drops and counts such frames. Frames of the training aspect but another size are resized to
the training size (320×240), so the grid is always 80×60.
"""
from __future__ import annotations

import contextlib
import logging
from pathlib import Path
from typing import Iterator, Sequence

import cv2
import numpy as np
import torch

from ..learned import net as netmod
from . import minilm
from .base import Backend, DenseFeatures, Frame, TextFeatures

log = logging.getLogger(__name__)
DEFAULT_WEIGHTS = Path(__file__).resolve().parents[1] / "data" / "learned_encoder.npz"


class FrameError(ValueError):
    """A frame this backend cannot encode (dropped and counted by the node)."""


@contextlib.contextmanager
def _denormals_flushed() -> Iterator[None]:
    """Flush denormals only while the net runs: black frames otherwise run 10x slower through
    BatchNorm, and the flag is process-wide floating-point state that other code (numpy, hypothesis)
    must not inherit."""
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


class LearnedBackend(Backend):
    name = "learned"
    privileged = False
    basis_of = "sim-labels"      # trained in the shipped sim-labels PCA basis

    def __init__(self, weights: str = "", model_path: str = "", device: str = "cpu") -> None:
        path = Path(weights) if weights else DEFAULT_WEIGHTS
        self.text = minilm.text_model(model_path, device)
        self.dim = self.text.dim
        loaded = netmod.load(path, expect_dim=self.dim)   # raises WeightsError naming the file
        self.weights_path = path
        self.meta = loaded.meta
        self.cfg = loaded.cfg
        self.device = torch.device(device)
        self.net = loaded.net.to(self.device)
        self.mean = loaded.mean
        self.components = loaded.components
        self.calibration = loaded.calibration
        if self.calibration is None:
            log.warning("%s has no relevance calibration: relevance stays on the network's own (lower) scale "
                        "(tools/train_encoder.py --calibrate %s adds it)", path, path)
        self._C = torch.from_numpy(self.components).to(self.device)
        self._mu = torch.from_numpy(self.mean).to(self.device)
        self._cmu = self._C @ self._mu
        self._mu2 = float(self._mu @ self._mu)

    # ------------------------------------------------------------------ text
    def encode_text(self, texts: Sequence[str]) -> TextFeatures:
        texts = tuple(texts)
        return TextFeatures(self.text.embed(texts), self.name, self.dim, texts)

    def relevance_scale(self, task: np.ndarray) -> float:
        return 1.0 if self.calibration is None else self.calibration.scale(task)

    # ------------------------------------------------------------------ image
    def check_frame(self, frame: Frame) -> tuple[np.ndarray, np.ndarray | None]:
        """The frame's RGB (and depth) at the training size, or FrameError."""
        rgb = frame.rgb
        if rgb is None:
            raise FrameError("the learned backend needs RGBD.rgb")
        rgb = np.asarray(rgb)
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise FrameError(f"rgb must be H×W×3 uint8, got {rgb.dtype} {rgb.shape}")
        h, w = rgb.shape[:2]
        W, H = self.cfg.width, self.cfg.height
        if h < 16 or w < 16 or abs(w / h - W / H) > 0.02 * (W / H):
            raise FrameError(f"rgb of {w}×{h} does not have the training frames' aspect ({W}×{H})")
        depth = frame.depth
        if depth is not None:
            depth = np.asarray(depth)
            if depth.shape != (h, w) or depth.dtype.kind != "f":
                raise FrameError(f"depth must be {h}×{w} float metres, got {depth.dtype} {depth.shape}")
        if (w, h) != (W, H):
            rgb = cv2.resize(np.ascontiguousarray(rgb), (W, H), interpolation=cv2.INTER_AREA if w > W else cv2.INTER_LINEAR)
            if depth is not None:
                depth = cv2.resize(np.ascontiguousarray(depth, np.float32), (W, H), interpolation=cv2.INTER_NEAREST)
        return rgb, depth

    def stride_for(self, frame: Frame) -> float:
        return 4.0 * frame.size[1] / self.cfg.width

    @torch.inference_mode()
    def codes(self, frame: Frame) -> torch.Tensor:
        """h×w×d network codes (coordinates in the weights' PCA basis)."""
        rgb, depth = self.check_frame(frame)
        x = netmod.prepare(rgb, depth, self.cfg.use_depth).to(self.device)
        with _denormals_flushed():
            return self.net(x)[0].permute(1, 2, 0).float()

    @torch.inference_mode()
    def encode_image(self, frame: Frame) -> DenseFeatures:
        z = self.codes(frame)
        f = torch.nn.functional.normalize(z @ self._C + self._mu, dim=-1)
        return DenseFeatures(f.cpu().numpy().astype(np.float32), self.name, self.dim, self.stride_for(frame))

    @torch.inference_mode()
    def encode_compressed(self, frame: Frame, mean: np.ndarray, components: np.ndarray) -> np.ndarray:
        """Exact and cheap in the basis the network was trained in: with f = (z·C + μ)/n,
        (f − μ)·Cᵀ = (z + C·μ)/n − C·μ. Any other basis goes through the full 384-d feature."""
        z = self.codes(frame)
        if components.shape == self.components.shape and np.array_equal(components, self.components) \
                and np.array_equal(mean, self.mean):
            n = netmod.feature_norm2(z, self._cmu, self._mu2).clamp_min(1e-12).sqrt()
            out = (z + self._cmu) / n[..., None] - self._cmu
            return out.cpu().numpy().astype(np.float32)
        f = torch.nn.functional.normalize(z @ self._C + self._mu, dim=-1).cpu().numpy()
        return ((f - mean) @ components.T).astype(np.float32)
