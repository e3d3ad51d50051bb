"""Synthetic submaps and task spaces with known ground truth, for tests and the benchmark.

A ``SynthWorld`` is a feature space laid out like a PCA-compressed language space: full
embeddings live in ``D`` dimensions around a common mean (so unrelated classes still have
cosine ~0.5, as CLIP/MiniLM embeddings do), and the ``d``-dimensional PCA basis spans the class
embeddings, so a class's compressed feature decodes back to its embedding.

A synthetic submap is a patch of room: a floor, two walls and box-shaped objects, with points
sampled on their surfaces, per-class features with noise and a few floaters (isolated
Gaussians with random features, as 3DGS maps have).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from operators.common.relevance import TaskSpace


def _orthonormal_rows(rng: np.random.Generator, rows: int, dim: int) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(dim, rows)))
    return q.T.astype(np.float32)


@dataclass(frozen=True)
class SynthWorld:
    components: np.ndarray   # d×D orthonormal rows
    mean: np.ndarray         # D
    codes: np.ndarray        # C×d: compressed feature of each class
    negatives: np.ndarray    # K×D unit

    @classmethod
    def make(cls, classes: int = 12, d: int = 24, full_dim: int = 384, negatives: int = 4,
             seed: int = 0) -> "SynthWorld":
        rng = np.random.default_rng(seed)
        comps = _orthonormal_rows(rng, d + 1, full_dim)
        mean, comps = comps[0], comps[1:]           # mean orthogonal to the basis, |mean| = 1
        codes = rng.normal(scale=1.0 / np.sqrt(d), size=(classes, d)).astype(np.float32)
        # canonical negatives ("object", "things", ...): generic, close to the common mean
        neg = mean + rng.normal(scale=0.3 / np.sqrt(d), size=(negatives, d)).astype(np.float32) @ comps
        neg /= np.linalg.norm(neg, axis=1, keepdims=True)
        return cls(comps, mean.astype(np.float32), codes, neg.astype(np.float32))

    @property
    def dim(self) -> int:
        return int(self.components.shape[0])

    def embedding(self, code: np.ndarray) -> np.ndarray:
        e = np.asarray(code, np.float32) @ self.components + self.mean
        return e / np.linalg.norm(e)

    def task(self, cls_id: int) -> TaskSpace:
        """The task space of a prompt that names class ``cls_id``."""
        return TaskSpace(embedding=self.embedding(self.codes[cls_id]), negatives=self.negatives,
                         mean=self.mean, components=self.components)

    def task_msg(self, cls_id: int, text: str = ""):
        from atlas_flow.messages import NDArray
        from operators.msgs import TaskEmbedding
        t = self.task(cls_id)
        return TaskEmbedding(text=text or f"class {cls_id}", backend="synthetic",
                             embedding=NDArray.of(t.embedding), negatives=NDArray.of(t.negatives),
                             pca_mean=NDArray.of(t.mean), pca_components=NDArray.of(t.components))

    def features(self, rng: np.random.Generator, cls_ids: np.ndarray, noise: float = 0.05) -> np.ndarray:
        f = self.codes[cls_ids] + rng.normal(scale=noise, size=(len(cls_ids), self.dim))
        return f.astype(np.float16)


@dataclass(frozen=True)
class SynthSubmap:
    positions: np.ndarray    # N×3 float32
    features: np.ndarray     # N×d float16
    instance: np.ndarray     # N int: 0 floor, 1-2 walls, 3.. objects, -1 floaters
    classes: np.ndarray      # N int: class of each point (-1 floaters)


def _box_surface(rng: np.random.Generator, n: int, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Uniform samples on the five visible faces (no bottom) of an axis-aligned box."""
    size = hi - lo
    areas = np.array([size[0] * size[1], size[1] * size[2], size[1] * size[2], size[0] * size[2], size[0] * size[2]])
    face = rng.choice(5, n, p=areas / areas.sum())
    u = rng.uniform(size=(n, 3))
    p = lo + u * size
    p[face == 0, 2] = hi[2]
    p[face == 1, 0] = lo[0]
    p[face == 2, 0] = hi[0]
    p[face == 3, 1] = lo[1]
    p[face == 4, 1] = hi[1]
    return p


def synthetic_submap(world: SynthWorld, n: int = 5000, objects: int = 8, size: float = 4.0,
                     floaters: float = 0.02, noise: float = 0.05, seed: int = 0,
                     origin: tuple[float, float] = (0.0, 0.0)) -> SynthSubmap:
    """A ``size``×``size`` m room patch; class 0 = floor, 1 = wall, 2.. objects (cycled)."""
    rng = np.random.default_rng(seed)
    ox, oy = origin
    n_float = int(round(n * floaters))
    n_floor, n_wall = int(0.3 * n), int(0.1 * n)
    n_obj = n - n_float - n_floor - 2 * n_wall
    parts_p, parts_i, parts_c = [], [], []
    floor = np.c_[rng.uniform(0, size, (n_floor, 2)), rng.normal(0, 0.01, n_floor)]
    wall_x = np.c_[rng.uniform(0, size, n_wall), np.full(n_wall, size), rng.uniform(0, 2.5, n_wall)]
    wall_y = np.c_[np.full(n_wall, 0.0), rng.uniform(0, size, n_wall), rng.uniform(0, 2.5, n_wall)]
    for inst, (p, c) in enumerate([(floor, 0), (wall_x, 1), (wall_y, 1)]):
        parts_p.append(p), parts_i.append(np.full(len(p), inst)), parts_c.append(np.full(len(p), c))
    # objects on a jittered grid so they stay apart (well-separated, as furniture usually is)
    side = int(np.ceil(np.sqrt(objects)))
    cell = (size - 0.6) / side
    slots = rng.permutation(side * side)[:objects]
    per = np.diff(np.linspace(0, n_obj, objects + 1).astype(int))
    n_classes = world.codes.shape[0]
    for k, (slot, cnt) in enumerate(zip(slots, per)):
        w = rng.uniform(0.25, 0.45, 2) * cell
        h = rng.uniform(0.3, 1.2)
        cx = 0.5 + (slot % side + 0.5) * cell + rng.uniform(-0.1, 0.1) * cell
        cy = 0.3 + (slot // side + 0.5) * cell + rng.uniform(-0.1, 0.1) * cell
        lo, hi = np.array([cx - w[0] / 2, cy - w[1] / 2, 0.0]), np.array([cx + w[0] / 2, cy + w[1] / 2, h])
        parts_p.append(_box_surface(rng, cnt, lo, hi))
        parts_i.append(np.full(cnt, 3 + k))
        parts_c.append(np.full(cnt, 2 + k % (n_classes - 2)))
    pos = np.concatenate(parts_p)
    inst = np.concatenate(parts_i)
    cls_ = np.concatenate(parts_c)
    feat = world.features(rng, cls_, noise)
    if n_float:
        fp = np.c_[rng.uniform(0, size, (n_float, 2)), rng.uniform(0, 2.5, n_float)]
        ff = rng.normal(scale=1.0 / np.sqrt(world.dim), size=(n_float, world.dim)).astype(np.float16)
        pos = np.concatenate([pos, fp])
        feat = np.concatenate([feat, ff])
        inst = np.concatenate([inst, np.full(n_float, -1)])
        cls_ = np.concatenate([cls_, np.full(n_float, -1)])
    pos = (pos + np.array([ox, oy, 0.0])).astype(np.float32)
    perm = rng.permutation(len(pos))
    return SynthSubmap(pos[perm], feat[perm], inst[perm], cls_[perm])
