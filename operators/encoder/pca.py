"""PCA compression of language features (ATLAS: 512 -> 24 with a basis fitted offline).

A basis is fitted once (``tools/fit_pca.py``, streaming through scikit-learn's
``IncrementalPCA``) and stored as ``.npz``: ``mean`` (D), ``components`` (k×D, orthonormal rows
sorted by explained variance), ``explained_variance`` (k) and a JSON ``meta`` string (backend,
dims, source, reconstruction table). Any ``d <= k`` can be used at run time: the first ``d``
rows of a k-component fit are the d-component fit.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

DATA_DIR = Path(__file__).resolve().parent / "data"
SIM_LABELS_PCA = DATA_DIR / "sim_labels_pca.npz"
REPORT_DIMS = (12, 24, 48, 128, 256)


@dataclass(frozen=True)
class PCABasis:
    mean: np.ndarray                   # D
    components: np.ndarray             # k×D
    explained_variance: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    @property
    def dim(self) -> int:
        return int(self.components.shape[0])

    @property
    def full_dim(self) -> int:
        return int(self.components.shape[1])

    @property
    def backend(self) -> str:
        return str(self.meta.get("backend", ""))

    def truncate(self, d: int) -> "PCABasis":
        if not 1 <= d <= self.dim:
            raise ValueError(f"PCA dim {d} not in 1..{self.dim} (the basis has {self.dim} components)")
        ev = None if self.explained_variance is None else self.explained_variance[:d]
        return PCABasis(self.mean, self.components[:d], ev, self.meta)

    def compress(self, x: np.ndarray) -> np.ndarray:
        """…×D features -> …×d."""
        x = np.asarray(x, np.float32)
        if x.shape[-1] != self.full_dim:
            raise ValueError(f"features are {x.shape[-1]}-d, the PCA basis is for {self.full_dim}-d")
        return (x - self.mean) @ self.components.T

    def decode(self, z: np.ndarray) -> np.ndarray:
        """…×d compressed features -> …×D (the inverse projection used for relevance)."""
        z = np.asarray(z, np.float32)
        if z.shape[-1] > self.dim:
            raise ValueError(f"features are {z.shape[-1]}-d, the PCA basis has {self.dim} components")
        return z @ self.components[: z.shape[-1]] + self.mean

    def save(self, path: str | Path) -> None:
        extra = {} if self.explained_variance is None else {"explained_variance": self.explained_variance}
        np.savez_compressed(str(path), mean=self.mean.astype(np.float32),
                            components=self.components.astype(np.float32),
                            meta=np.array(json.dumps(self.meta)), **extra)

    @classmethod
    def load(cls, path: str | Path) -> "PCABasis":
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"PCA basis not found: {p} (fit one with tools/fit_pca.py)")
        with np.load(str(p), allow_pickle=False) as z:
            missing = {"mean", "components"} - set(z.files)
            if missing:
                raise ValueError(f"{p}: not a PCA basis (missing {sorted(missing)})")
            meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
            ev = z["explained_variance"].astype(np.float32) if "explained_variance" in z.files else None
            return cls(z["mean"].astype(np.float32), z["components"].astype(np.float32), ev, meta)


def reconstruction_cosine(basis: PCABasis, x: np.ndarray, dims: Sequence[int] = REPORT_DIMS) -> dict[int, float]:
    """Mean cosine similarity between features and their d-dimensional round trip, per d (the
    ATLAS paper's PCA figure). Dims above the basis size are left out."""
    x = np.asarray(x, np.float32).reshape(-1, basis.full_dim)
    out = {}
    for d in dims:
        if d > basis.dim:
            continue
        b = basis.truncate(d)
        r = b.decode(b.compress(x))
        cos = np.sum(r * x, -1) / np.maximum(np.linalg.norm(r, axis=-1) * np.linalg.norm(x, axis=-1), 1e-12)
        out[int(d)] = float(cos.mean())
    return out


class StreamingPCA:
    """IncrementalPCA fed in chunks of any size. Rows are buffered and handed over in batches
    of ``batch_size``, always keeping at least ``n_components`` back so that the last batch
    is never too small for IncrementalPCA (no sample is dropped)."""

    def __init__(self, n_components: int, batch_size: int = 2048) -> None:
        from sklearn.decomposition import IncrementalPCA
        self.n_components = int(n_components)
        self.batch_size = max(int(batch_size), self.n_components)
        self._ipca = IncrementalPCA(n_components=self.n_components)
        self._buf = np.zeros((0, 0), np.float32)
        self.n_seen = 0

    def add(self, x: np.ndarray) -> None:
        x = np.asarray(x, np.float32)
        x = x.reshape(-1, x.shape[-1])
        if not len(x):
            return
        self._buf = x.copy() if not self._buf.size else np.concatenate([self._buf, x])
        self.n_seen += len(x)
        while len(self._buf) >= self.batch_size + self.n_components:
            self._ipca.partial_fit(self._buf[: self.batch_size])
            self._buf = self._buf[self.batch_size:]

    def finish(self, meta: dict | None = None) -> PCABasis:
        if len(self._buf) < self.n_components:
            raise ValueError(f"{self.n_seen} samples are not enough for {self.n_components} components")
        self._ipca.partial_fit(self._buf)
        self._buf = np.zeros((0, 0), np.float32)
        ip = self._ipca
        m = dict(meta or {})
        m.update(full_dim=int(ip.components_.shape[1]), n_components=self.n_components,
                 n_samples=int(ip.n_samples_seen_))
        return PCABasis(ip.mean_.astype(np.float32), ip.components_.astype(np.float32),
                        ip.explained_variance_.astype(np.float32), m)


def fit(chunks: Iterable[np.ndarray], n_components: int, meta: dict | None = None,
        batch_size: int = 2048) -> PCABasis:
    """Fit a basis streaming over chunks of N×D features."""
    s = StreamingPCA(n_components, batch_size)
    for c in chunks:
        s.add(c)
    return s.finish(meta)
