"""Task relevance of compressed language features, implemented once for clusterer, mapper and
judge. Features are decoded with the PCA basis carried by the ``TaskEmbedding`` message and
compared with the task embedding:

- ``cosine``: cos(decode(f), t)
- ``pairwise`` (LERF-style): min over canonical negatives n of
  exp(τ·cos(f, t)) / (exp(τ·cos(f, t)) + exp(τ·cos(f, n)))  — in (0, 1), 0.5 = no preference.
  Since the min of those sigmoids is sigmoid(τ·(cos(f, t) − max_n cos(f, n))), τ changes only
  the scale, never the order.

Default: ``cosine`` — what the ATLAS paper scores its tree nodes with — kept after measuring
both through the whole sim-labels pipeline (docs/encoder.md has the tables). On 114 frames
rendered by the simulator looking at the targets of its task catalogue, both modes put the
target class first in 96.5 % of frames, and cosine separates target pixels from the rest with
one threshold slightly better (pooled pixel ROC AUC 0.986 vs 0.984). On class lists
(``atlas-flow relevance --catalogue``) cosine is as good or better except on one held-out set:
23/23 vs 23/23 catalogue prompts first in their world (AUC 0.969 vs 0.967), 22/23 vs 21/23
over all classes, 13/13 held-out prompts in both, 12/13 vs 13/13 held out over all classes.
``pairwise`` stays available; its τ = 10 default gave the largest mean target-vs-best-other gap
of the τ that do not saturate float32 (1, 3, 10, 30; 100 ties). Thresholds on either scale
depend on the backend: set them per backend.

``calibrated``: cosine divided by the task's own score after compression,
cos(decode(compress(t)), t) — the best any feature in the compressed space can reach. Raw
cosines of different prompts live on different scales (the right class scores 0.62 for "find
cushions" but 0.56 for "find plants"; the wrong couch 0.56 for cushions), so one absolute
threshold cannot serve re-tasking; on the calibrated scale the target classes of the task
catalogue score 0.82-0.98 and their nearest wrong classes 0.56-0.84, so thresholds of ~0.8
carry over between prompts (judge and planners use this mode in the mission graphs).
A backend whose features sit farther from the text embeddings than the oracle's (the learned
encoder: its cushion pixels score 0.43 where sim-labels' score 0.82) sends a ``relevance_scale``
with the task (``TaskEmbedding.relevance_scale``, from its own calibration): the calibrated
score is further divided by it, so the same thresholds serve both backends.

Decoding is done implicitly: the PCA rows are orthonormal, so for f = z·C + μ
  f·t = z·(C t) + μ·t   and   |f|² = |z|² + 2 z·(C μ) + |μ|²,
which costs O(d) per feature instead of O(D) and never builds the N×D array. Bases whose rows
are not orthonormal (to 1e-3) are decoded explicitly.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

MODES = ("cosine", "pairwise", "calibrated")
DEFAULT_MODE = "cosine"
DEFAULT_TEMPERATURE = 10.0


@dataclass(frozen=True)
class TaskSpace:
    """The numeric part of a TaskEmbedding, as plain arrays."""

    embedding: np.ndarray        # D
    negatives: np.ndarray        # K×D
    mean: np.ndarray             # D
    components: np.ndarray       # d×D
    scale: float = 1.0           # the backend's relevance scale (``TaskEmbedding.relevance_scale``)
    vocabulary: np.ndarray | None = None   # V×D the encoder's class embeddings (``TaskEmbedding.vocabulary``)
    surface: np.ndarray | None = None      # V bools: the class is a surface or a place (floor, road, pier)

    @classmethod
    def from_msg(cls, msg) -> "TaskSpace":
        return cls(
            embedding=np.asarray(msg.embedding.array(), np.float32),
            negatives=np.asarray(msg.negatives.array(), np.float32).reshape(-1, msg.embedding.shape[0]),
            mean=np.asarray(msg.pca_mean.array(), np.float32),
            components=np.asarray(msg.pca_components.array(), np.float32),
            scale=float(msg.relevance_scale),
            vocabulary=None if msg.vocabulary is None else
            np.asarray(msg.vocabulary.array(), np.float32).reshape(-1, msg.embedding.shape[0]),
            surface=np.asarray(msg.vocabulary_surface, bool) if msg.vocabulary_surface else None,
        )

    @property
    def dim(self) -> int:
        return int(self.components.shape[0])

    def decode(self, compressed: np.ndarray) -> np.ndarray:
        """d-dimensional features (…×d) back to the full D-dimensional space (…×D)."""
        return np.asarray(compressed, np.float32) @ self.components + self.mean

    def compress(self, full: np.ndarray) -> np.ndarray:
        """Full features (…×D) to the compressed space (…×d)."""
        return (np.asarray(full, np.float32) - self.mean) @ self.components.T

    # ---- precomputed projections for the implicit decode
    @cached_property
    def _orthonormal(self) -> bool:
        c = self.components.astype(np.float64)
        return bool(np.allclose(c @ c.T, np.eye(len(c)), atol=1e-3))

    @cached_property
    def _queries(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Unit query rows Q (task first, then negatives; (1+K)×D), C·Qᵀ (d×(1+K)), μ·Qᵀ, C·μ, |μ|²."""
        q = _unit(np.vstack([self.embedding[None], self.negatives]).astype(np.float32))
        c = self.components.astype(np.float32)
        return c @ q.T, (self.mean @ q.T).astype(np.float32), (c @ self.mean).astype(np.float32), \
            float(self.mean @ self.mean)


    @cached_property
    def _vocabulary_space(self) -> "TaskSpace":
        """The vocabulary as the query rows of a TaskSpace (first class, then the rest), so that
        ``_cosines`` scores a feature against every class with projections made once per task."""
        v = self.vocabulary
        return TaskSpace(v[0], v[1:], self.mean, self.components)


def _unit(x: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(x, axis=-1, keepdims=True)
    return x / np.maximum(n, 1e-8)


def _cosines(compressed: np.ndarray, task: TaskSpace) -> np.ndarray:
    """N×(1+K): cos(decode(f), task) then cos(decode(f), negative_k)."""
    z = np.asarray(compressed, np.float32)
    if z.shape[-1] != task.dim:
        raise ValueError(f"features are {z.shape[-1]}-d, the task's PCA basis has {task.dim} components")
    if not task._orthonormal:
        f = _unit(task.decode(z))
        q = _unit(np.vstack([task.embedding[None], task.negatives]))
        return f @ q.T
    cq, mq, cm, mm = task._queries
    dots = z @ cq + mq
    norm2 = np.einsum("nd,nd->n", z, z) + 2.0 * (z @ cm) + mm
    return dots / np.sqrt(np.maximum(norm2, 1e-16))[:, None]


def self_score(task: TaskSpace) -> float:
    """cos(decode(compress(t)), t): how well the compressed space can express the task."""
    z = task.compress(task.embedding[None])
    return max(float(_cosines(z, task)[0, 0]), 1e-3)


def relevance(compressed: np.ndarray, task: TaskSpace, mode: str = DEFAULT_MODE,
              temperature: float = DEFAULT_TEMPERATURE) -> np.ndarray:
    """Score features (…×d compressed) against the task; returns an array of shape (…)."""
    if mode not in MODES:
        raise ValueError(f"unknown relevance mode {mode!r} (one of {', '.join(MODES)})")
    compressed = np.asarray(compressed)
    shape = compressed.shape[:-1]
    cos = _cosines(compressed.reshape(-1, compressed.shape[-1]), task)
    pos = cos[:, 0]
    if mode == "cosine":
        return pos.reshape(shape)
    if mode == "calibrated":
        return (pos / (self_score(task) * max(task.scale, 1e-3))).reshape(shape)
    if cos.shape[1] == 1:
        raise ValueError("pairwise relevance needs canonical negatives (the task has none)")
    # exp(a)/(exp(a)+exp(b)) = sigmoid(a-b); min over negatives = sigmoid of the smallest gap
    gap = pos - cos[:, 1:].max(axis=1)
    return (1.0 / (1.0 + np.exp(-temperature * gap))).reshape(shape)


def nearest_class(compressed: np.ndarray, task: TaskSpace) -> np.ndarray:
    """Index into ``task.vocabulary`` of the class each feature (…×d compressed) is most similar to."""
    if task.vocabulary is None or not len(task.vocabulary):
        raise ValueError("the task carries no vocabulary")
    z = np.asarray(compressed)
    return _cosines(z.reshape(-1, z.shape[-1]), task._vocabulary_space).argmax(axis=1).reshape(z.shape[:-1])


def class_scores(task: TaskSpace) -> np.ndarray:
    """Relevance of each vocabulary class to the task: its own embedding, compressed, on the calibrated
    scale without a backend scale (what the oracle's feature of that class would score)."""
    if task.vocabulary is None or not len(task.vocabulary):
        raise ValueError("the task carries no vocabulary")
    oracle = TaskSpace(task.embedding, task.negatives, task.mean, task.components)
    return relevance(task.compress(_unit(task.vocabulary)), oracle, mode="calibrated")


@dataclass(frozen=True)
class ClassCap:
    """A feature nearest a class the task does not name scores at most that class's own relevance:
    a street beside parked cars that scores 1.0 for "find the parking lot" is nearer "road", and a
    road is worth what a road is worth to that task.  Built once per task (``of``)."""

    task: TaskSpace                 # the full task (its vocabulary space)
    caps: np.ndarray                # per class: +inf where the task names it, else its own relevance

    @classmethod
    def of(cls, task: TaskSpace, threshold: float) -> ClassCap:
        """Unnamed classes stay below ``threshold`` (the target tier): a surface the task names beside
        an object (the road of "road blockage") scores as the place, not as the thing."""
        caps = np.minimum(class_scores(task).astype(np.float64), threshold - 1e-3)
        caps[task_classes(task, threshold)] = np.inf
        return cls(task, caps)

    def apply(self, rel: np.ndarray, compressed: np.ndarray) -> np.ndarray:
        """``rel`` (…) of ``compressed`` (…×d), capped."""
        if not np.size(rel):
            return rel
        return np.minimum(rel, self.caps[nearest_class(compressed, self.task)]).astype(np.asarray(rel).dtype)


def task_classes(task: TaskSpace, threshold: float) -> np.ndarray:
    """The vocabulary classes the task names: those whose own embedding, compressed, scores at least
    ``threshold`` on the calibrated scale without a backend scale (as the oracle's feature of that class
    would), and always the best one. Indices into ``task.vocabulary``.

    Where it names objects and surfaces both, only the objects: the surface says where the thing is
    ("inspect road blockage" names the barrier 0.84 and the road 0.80 — every road in the park was a
    target, outdoor-2 tuning seed 1, session 18). A task naming only surfaces (a parking lot, a pier's
    entrance) keeps them."""
    if task.vocabulary is None or not len(task.vocabulary):
        raise ValueError("the task carries no vocabulary")
    r = class_scores(task)
    named = np.union1d(np.nonzero(r >= threshold)[0], [int(np.argmax(r))])
    if task.surface is not None and len(task.surface) == len(r):
        things = named[~task.surface[named]]
        if len(things):
            return things
    return named
