"""The backend interface: image -> dense feature map, text -> vector, in one embedding space."""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np


@dataclass(frozen=True)
class Frame:
    """What a backend may look at. ``labels``/``classes`` come only from a simulator."""

    rgb: np.ndarray | None = None            # H×W×3 uint8
    labels: np.ndarray | None = None         # H×W int, index into ``classes``
    depth: np.ndarray | None = None          # H×W float32 metres, 0 = none (backends that use depth)
    classes: Sequence[str] = ()
    stamp: int = 0                           # seeds per-frame randomness (deterministic replay)

    @property
    def size(self) -> tuple[int, int]:
        a = self.rgb if self.rgb is not None else self.labels
        if a is None:
            raise ValueError("frame has neither rgb nor labels")
        return int(a.shape[0]), int(a.shape[1])


@dataclass(frozen=True)
class DenseFeatures:
    """Unit-norm features on a grid of ``stride`` input pixels per cell (the last cells may
    cover padding when the image size is not a multiple of the stride)."""

    features: np.ndarray                     # H'×W'×D float32
    backend: str
    dim: int
    stride: float
    privileged: bool = False
    objectness: np.ndarray | None = None     # H'×W' in [0, 1] where the backend predicts it


@dataclass(frozen=True)
class TextFeatures:
    vectors: np.ndarray                      # N×D float32, unit norm
    backend: str
    dim: int
    texts: tuple[str, ...] = field(default=())


class Backend(ABC):
    name: str = ""
    dim: int = 0
    privileged: bool = False

    @abstractmethod
    def encode_image(self, frame: Frame) -> DenseFeatures:
        """Dense features of one frame."""

    @abstractmethod
    def encode_text(self, texts: Sequence[str]) -> TextFeatures:
        """One unit vector per text, in the same space as the image features."""

    def encode_compressed(self, frame: Frame, mean: np.ndarray, components: np.ndarray) -> np.ndarray:
        """``(unit features - mean) @ components.T`` on the grid. Backends with a cheaper exact
        route (sim-labels) override this."""
        f = self.encode_image(frame).features
        return (f - mean) @ components.T

    def relevance_scale(self, task: np.ndarray) -> float:
        """How far this backend's image features reach towards the text embedding ``task``,
        relative to the sim-labels oracle's (1.0: on the oracle's scale; see
        ``operators.encoder.learned.calibration``)."""
        return 1.0


def unit(x: np.ndarray, axis: int = -1) -> np.ndarray:
    n = np.linalg.norm(x, axis=axis, keepdims=True)
    return x / np.maximum(n, 1e-12)
