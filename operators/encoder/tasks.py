"""Task embeddings straight from text, for tools and tests of other parts (clusterer, mapper,
judge) that need a real ``TaskSpace`` / ``TaskEmbedding`` without running the encoder node.

    from operators.encoder.tasks import task_space, class_features
    ts = task_space("find cushions")                      # sim-labels, shipped 24-d basis
    scores = relevance(class_features(["couch", "cushion"]), ts)
"""
from __future__ import annotations

import json
import threading
from typing import Any, Sequence

import numpy as np

from atlas_flow.messages import Header
from operators.common.relevance import DEFAULT_MODE, DEFAULT_TEMPERATURE, TaskSpace, relevance
from operators.msgs import TaskEmbedding

from .backends import Frame
from .core import EncoderCore
from .vocabulary import SIM_CLASSES

_cores: dict[str, EncoderCore] = {}
_lock = threading.Lock()


def encoder(backend: str = "sim-labels", pca_path: str = "", dim: int = 24,
            options: dict[str, Any] | None = None) -> EncoderCore:
    """A shared (per process) encoder core; building one loads a model, so they are cached."""
    key = json.dumps([backend, str(pca_path), dim, options or {}], sort_keys=True)
    with _lock:
        core = _cores.get(key)
        if core is None:
            core = _cores[key] = EncoderCore.build(backend, options, pca_path, dim)
        return core


def task_space(text: str, backend: str = "sim-labels", pca_path: str = "", dim: int = 24,
               options: dict[str, Any] | None = None) -> TaskSpace:
    return encoder(backend, pca_path, dim, options).task_space(text)


def task_embedding(text: str, backend: str = "sim-labels", pca_path: str = "", dim: int = 24,
                   options: dict[str, Any] | None = None, header: Header | None = None) -> TaskEmbedding:
    return encoder(backend, pca_path, dim, options).task_message(text, header)


def class_features(classes: Sequence[str], pca_path: str = "", dim: int = 24) -> np.ndarray:
    """C×d compressed ``sim-labels`` features of classes, as the encoder emits them for pixels
    of that class (a one-cell frame per class)."""
    core = encoder("sim-labels", pca_path, dim)
    labels = np.arange(len(classes)).reshape(-1, 1).repeat(core.backend.stride, 0).repeat(core.backend.stride, 1)
    z = core.features(Frame(labels=labels, classes=tuple(classes)))
    return z[:, 0, :].astype(np.float32)


def class_relevance(prompt: str, classes: Sequence[str] = SIM_CLASSES, mode: str = DEFAULT_MODE,
                    temperature: float = DEFAULT_TEMPERATURE, pca_path: str = "", dim: int = 24) -> dict[str, float]:
    """Relevance of every class to ``prompt`` through the whole sim-labels pipeline
    (class description -> MiniLM -> PCA -> relevance)."""
    scores = relevance(class_features(classes, pca_path, dim), task_space(prompt, pca_path=pca_path, dim=dim),
                       mode, temperature)
    return {c: float(s) for c, s in zip(classes, scores)}
