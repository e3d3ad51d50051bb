"""``sim-labels``: the simulator's per-pixel class label turned into the text embedding of that
class's description (MiniLM, 384-d). A privileged sensor: it reads ground-truth labels.

A cell of the output grid covers ``stride``×``stride`` pixels; its feature is the embedding of
the class covering most of it (ties: the lower class id), or with ``mix_cells`` the normalised
area-weighted mean of the embeddings under it. Mixing is off by default because the mean of two
related classes can score higher for a task than either class alone (cushion + couch beats
cushion for "find cushions"), which would move relevance peaks onto boundaries. Optional
imperfections (all seeded per frame from ``seed`` and the frame stamp, so replay is deterministic):

- ``blur_sigma``: Gaussian blur of the class weights, in output cells (spatial bleeding);
- ``noise_std``: additive Gaussian noise of expected norm ``noise_std`` per feature, then
  renormalised (features are unit vectors, so 0.3 is a lot);
- ``label_dropout``: probability that a class present in a frame is missed in that frame
  (its pixels get the "unknown" feature), like a detector missing an object.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
from scipy.ndimage import gaussian_filter

from .. import vocabulary
from . import minilm
from .base import Backend, DenseFeatures, Frame, TextFeatures, unit

# What a pixel with no (known) label looks like: deliberately vague.
UNKNOWN_PHRASE = "something indistinct"


class SimLabelsBackend(Backend):
    name = "sim-labels"
    privileged = True

    def __init__(self, output_stride: int = 4, blur_sigma: float = 0.0, noise_std: float = 0.0,
                 label_dropout: float = 0.0, seed: int = 0, mix_cells: bool = False,
                 descriptions: Mapping[str, Sequence[str] | str] | None = None,
                 model_path: str = "", device: str = "cpu") -> None:
        if output_stride < 1:
            raise ValueError(f"output_stride must be >= 1, got {output_stride}")
        if not 0.0 <= label_dropout <= 1.0:
            raise ValueError(f"label_dropout must be in [0, 1], got {label_dropout}")
        if blur_sigma < 0 or noise_std < 0:
            raise ValueError("blur_sigma and noise_std must be >= 0")
        self.stride = int(output_stride)
        self.blur_sigma = float(blur_sigma)
        self.noise_std = float(noise_std)
        self.label_dropout = float(label_dropout)
        self.seed = int(seed)
        self.mix_cells = bool(mix_cells)
        self.descriptions = {k: (v,) if isinstance(v, str) else tuple(v)
                             for k, v in (descriptions or {}).items()}
        self.text = minilm.text_model(model_path, device)
        self.dim = self.text.dim
        self._class_cache: dict[tuple[str, ...], np.ndarray] = {}

    # ------------------------------------------------------------------ text
    def _embed_cached(self, texts: Sequence[str]) -> np.ndarray:
        return self.text.embed(texts)

    def encode_text(self, texts: Sequence[str]) -> TextFeatures:
        texts = tuple(texts)
        return TextFeatures(self._embed_cached(texts), self.name, self.dim, texts)

    def class_embedding(self, name: str) -> np.ndarray:
        """Normalised mean of the embeddings of the class's descriptions ("unknown"-like names:
        the unknown feature)."""
        if vocabulary.normalize_name(name) in vocabulary.UNKNOWN_NAMES and name not in self.descriptions:
            return self._embed_cached([UNKNOWN_PHRASE])[0]
        return unit(self._embed_cached(vocabulary.describe(name, self.descriptions)).mean(0))

    def class_embeddings(self, classes: Sequence[str]) -> np.ndarray:
        """C+1 rows: one per class, then the "unknown" feature."""
        key = tuple(classes)
        table = self._class_cache.get(key)
        if table is None:
            rows = [self.class_embedding(c) for c in key] + [self._embed_cached([UNKNOWN_PHRASE])[0]]
            table = np.stack(rows).astype(np.float32)
            self._class_cache[key] = table
        return table

    # ------------------------------------------------------------------ image
    def _weights(self, frame: Frame) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
        """Per-cell class weights (n_cells × K) over the K classes present (+ unknown), the
        embedding rows they refer to (K × D), and the grid shape."""
        if frame.labels is None:
            raise ValueError("the sim-labels backend needs RGBD.labels (a simulated camera)")
        lab = np.asarray(frame.labels)
        if lab.ndim != 2:
            raise ValueError(f"labels must be H×W, got shape {lab.shape}")
        n_cls = len(frame.classes)
        table = self.class_embeddings(frame.classes)
        s = self.stride
        h, w = lab.shape
        gh, gw = -(-h // s), -(-w // s)
        if gh * s != h or gw * s != w:
            lab = np.pad(lab, ((0, gh * s - h), (0, gw * s - w)), mode="edge")
        lab = lab.astype(np.int64, copy=False)
        lab = np.where((lab >= 0) & (lab < n_cls), lab, n_cls)   # unknown ids -> last row
        present = np.unique(lab)
        if self.label_dropout > 0:
            rng = self._rng(frame.stamp, 1)
            known = present[present < n_cls]
            dropped = known[rng.random(known.size) < self.label_dropout]
            if dropped.size:
                lab = np.where(np.isin(lab, dropped), n_cls, lab)
                present = np.unique(lab)
        compact = np.searchsorted(present, lab)                  # 0..K-1
        cell = (np.arange(gh)[:, None, None, None] * gw + np.arange(gw)[None, None, :, None])
        cell = np.broadcast_to(cell, (gh, s, gw, s)).reshape(-1)
        k = present.size
        counts = np.bincount(cell * k + compact.reshape(gh, s, gw, s).reshape(-1),
                             minlength=gh * gw * k).reshape(gh * gw, k).astype(np.float32)
        if self.mix_cells:
            weights = counts / float(s * s)
        else:
            weights = np.zeros_like(counts)
            weights[np.arange(len(counts)), counts.argmax(1)] = 1.0
        if self.blur_sigma > 0:
            weights = gaussian_filter(weights.reshape(gh, gw, k), sigma=(self.blur_sigma, self.blur_sigma, 0),
                                      mode="nearest").reshape(gh * gw, k)
        return weights, table[present], (gh, gw)

    def _rng(self, stamp: int, stream: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, int(stamp) & 0xFFFFFFFFFFFF, stream])

    def _noisy(self, f: np.ndarray, stamp: int) -> np.ndarray:
        if self.noise_std > 0:
            f = f + self._rng(stamp, 2).standard_normal(f.shape, dtype=np.float32) * (
                self.noise_std / np.sqrt(self.dim))
        return unit(f)

    def encode_image(self, frame: Frame) -> DenseFeatures:
        weights, rows, (gh, gw) = self._weights(frame)
        f = self._noisy(weights @ rows, frame.stamp)
        return DenseFeatures(f.reshape(gh, gw, self.dim).astype(np.float32), self.name, self.dim,
                             float(self.stride), privileged=True)

    def encode_compressed(self, frame: Frame, mean: np.ndarray, components: np.ndarray) -> np.ndarray:
        """Exact without forming the n×D features: with f = Σ_k w_k e_k, |f|² = wᵀGw (G the
        Gram matrix of the K rows present) and compression is linear in f. Isotropic noise is
        drawn in the same reduced form — its d components in the basis, its dot product with
        the part of f outside the basis and its squared norm outside — which has exactly the
        distribution of full-dimensional noise followed by compression."""
        weights, rows, (gh, gw) = self._weights(frame)
        c = components.astype(np.float32)
        proj = weights @ (rows @ c.T)                                     # f·Cᵀ, n×d
        norm2 = np.einsum("nk,kl,nl->n", weights, rows @ rows.T, weights)
        if self.noise_std > 0:
            n, d = proj.shape
            s = self.noise_std / np.sqrt(self.dim)
            rng = self._rng(frame.stamp, 2)
            a = rng.standard_normal((n, d), dtype=np.float32) * s         # noise in the basis
            perp2 = np.maximum(norm2 - np.einsum("nd,nd->n", proj, proj), 0.0)
            cross = s * np.sqrt(perp2) * rng.standard_normal(n, dtype=np.float32)
            outside2 = (s * s * rng.chisquare(self.dim - d, n).astype(np.float32) if self.dim > d
                        else np.zeros(n, np.float32))
            norm2 = norm2 + 2.0 * (np.einsum("nd,nd->n", proj, a) + cross) + np.einsum("nd,nd->n", a, a) + outside2
            proj = proj + a
        z = proj / np.sqrt(np.maximum(norm2, 1e-24))[:, None] - mean @ c.T
        return z.reshape(gh, gw, -1).astype(np.float32)
