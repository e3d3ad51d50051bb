"""The encoder's algorithm core: a backend plus a PCA basis. No transport in here."""
from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from atlas_flow.messages import Header, NDArray
from operators.common.relevance import TaskSpace
from operators.msgs import TaskEmbedding

from .backends import Backend, Frame, make_backend
from .pca import SIM_LABELS_PCA, PCABasis
from .vocabulary import NEGATIVES, SIM_CLASSES, SURFACE_CLASSES, describe

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Task:
    text: str
    embedding: np.ndarray        # D, unit
    negatives: np.ndarray        # K×D, unit
    relevance_scale: float = 1.0  # Backend.relevance_scale of the embedding


def default_pca_path(backend: str) -> Path | None:
    # the learned encoder was trained in the sim-labels basis (its weights carry a copy)
    return SIM_LABELS_PCA if backend in ("sim-labels", "learned") else None


def load_basis(backend: str, path: str | Path = "", dim: int = 24) -> PCABasis:
    p = Path(path) if path else default_pca_path(backend)
    if p is None:
        raise FileNotFoundError(
            f"the {backend} backend needs a PCA basis fitted on its features: set the encoder param "
            f"pca.path (make one with: python tools/fit_pca.py --backend {backend} --images DIR "
            f"--weights W --out basis.npz)")
    return PCABasis.load(p).truncate(dim)


class EncoderCore:
    """Frames to compressed feature maps, prompts to task embeddings, in one backend's space."""

    def __init__(self, backend: Backend, basis: PCABasis, negatives: Sequence[str] = NEGATIVES) -> None:
        if basis.full_dim != backend.dim:
            raise ValueError(f"PCA basis is for {basis.full_dim}-d features ({basis.backend or 'unknown backend'}), "
                             f"the {backend.name} backend gives {backend.dim}-d")
        if basis.backend and basis.backend not in (backend.name, getattr(backend, "basis_of", "")):
            log.warning("PCA basis was fitted on %s features, used with %s", basis.backend, backend.name)
        self.backend = backend
        self.basis = basis
        self.negative_texts = tuple(negatives)
        self._negatives = backend.encode_text(self.negative_texts).vectors

    @classmethod
    def build(cls, backend: str, options: dict[str, Any] | None = None, pca_path: str | Path = "",
              pca_dim: int = 24) -> "EncoderCore":
        basis = load_basis(backend, pca_path, pca_dim)   # before the backend: fail fast and cheap
        return cls(make_backend(backend, **(options or {})), basis)

    @property
    def name(self) -> str:
        return self.backend.name

    @property
    def dim(self) -> int:
        return self.basis.dim

    @property
    def full_dim(self) -> int:
        return self.backend.dim

    @property
    def privileged(self) -> bool:
        return self.backend.privileged

    def features(self, frame: Frame) -> np.ndarray:
        """H'×W'×d float16 compressed features of one frame."""
        z = self.backend.encode_compressed(frame, self.basis.mean, self.basis.components)
        return z.astype(np.float16)

    def task(self, text: str) -> Task:
        if not text.strip():
            raise ValueError("empty task prompt")
        vec = self.backend.encode_text([text]).vectors[0]
        return Task(text, vec, self._negatives, self.backend.relevance_scale(vec))

    def task_space(self, text: str) -> TaskSpace:
        t = self.task(text)
        return TaskSpace(t.embedding, t.negatives, self.basis.mean, self.basis.components, t.relevance_scale)

    def task_message(self, text: str, header: Header | None = None) -> TaskEmbedding:
        t = self.task(text)
        return TaskEmbedding(
            header=header or Header(), text=text, backend=self.name,
            embedding=NDArray.of(t.embedding.astype(np.float32)),
            negatives=NDArray.of(t.negatives.astype(np.float32)),
            pca_mean=NDArray.of(self.basis.mean.astype(np.float32)),
            pca_components=NDArray.of(self.basis.components.astype(np.float32)),
            privileged=self.privileged, relevance_scale=t.relevance_scale,
            vocabulary=NDArray.of(self.vocabulary.astype(np.float32)),
            vocabulary_surface=[c in SURFACE_CLASSES for c in SIM_CLASSES])

    @cached_property
    def vocabulary(self) -> np.ndarray:
        """V×D: each class of the vocabulary (``vocabulary.SIM_CLASSES``) as the mean of its
        descriptions' embeddings, unit norm — what the judge checks hot pixels against."""
        texts = [list(describe(c)) for c in SIM_CLASSES]
        vecs = self.backend.encode_text([t for ts in texts for t in ts]).vectors     # one batch
        ends = np.cumsum([len(ts) for ts in texts])
        v = np.stack([vecs[e - len(ts):e].mean(0) for ts, e in zip(texts, ends)]).astype(np.float32)
        return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-8)
