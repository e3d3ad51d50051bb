"""Task relevance of compressed language features, implemented once for clusterer, mapper and
judge. Features are decoded with the PCA basis carried by the ``TaskEmbedding`` message and
compared with the task embedding:

- ``cosine``: cos(decode(f), t)
- ``pairwise`` (LERF-style): min over canonical negatives n of
  exp(τ·cos(f, t)) / (exp(τ·cos(f, t)) + exp(τ·cos(f, n)))  — in (0, 1), 0.5 = no preference.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MODES = ("cosine", "pairwise")


@dataclass(frozen=True)
class TaskSpace:
    """The numeric part of a TaskEmbedding, as plain arrays."""

    embedding: np.ndarray        # D
    negatives: np.ndarray        # K×D
    mean: np.ndarray             # D
    components: np.ndarray       # d×D

    @classmethod
    def from_msg(cls, msg) -> "TaskSpace":
        return cls(
            embedding=np.asarray(msg.embedding.array(), np.float32),
            negatives=np.asarray(msg.negatives.array(), np.float32).reshape(-1, msg.embedding.shape[0]),
            mean=np.asarray(msg.pca_mean.array(), np.float32),
            components=np.asarray(msg.pca_components.array(), np.float32),
        )

    def decode(self, compressed: np.ndarray) -> np.ndarray:
        """d-dimensional features (…×d) back to the full D-dimensional space (…×D)."""
        return np.asarray(compressed, np.float32) @ self.components + self.mean


def _unit(x: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(x, axis=-1, keepdims=True)
    return x / np.maximum(n, 1e-8)


def relevance(compressed: np.ndarray, task: TaskSpace, mode: str = "pairwise",
              temperature: float = 10.0) -> np.ndarray:
    """Score features (…×d compressed) against the task; returns an array of shape (…)."""
    if mode not in MODES:
        raise ValueError(f"unknown relevance mode {mode!r} (one of {', '.join(MODES)})")
    shape = compressed.shape[:-1]
    f = _unit(task.decode(compressed.reshape(-1, compressed.shape[-1])))
    pos = f @ _unit(task.embedding)
    if mode == "cosine":
        return pos.reshape(shape)
    neg = f @ _unit(task.negatives).T                         # N×K
    # exp(a)/(exp(a)+exp(b)) = sigmoid(a-b); min over negatives
    s = 1.0 / (1.0 + np.exp(-temperature * (pos[:, None] - neg)))
    return s.min(axis=1).reshape(shape)
