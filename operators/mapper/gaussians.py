"""A set of isotropic language-embedded Gaussians, stored as raw (pre-activation) tensors.

Fields (N rows each): ``means`` N×3 (metres, in the frame of the submap's anchor),
``log_sigma`` N (σ = exp), ``logit_opacity`` N (o = sigmoid), ``colors`` N×3 (RGB in [0, 1],
unconstrained while fitting, clamped when rendered or exported), ``features`` N×d.
Everything is float32, so host/disk copies round-trip bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch
from torch import Tensor

FIELDS = ("means", "log_sigma", "logit_opacity", "colors", "features")


@dataclass
class GaussianSet:
    means: Tensor
    log_sigma: Tensor
    logit_opacity: Tensor
    colors: Tensor
    features: Tensor

    def __post_init__(self) -> None:
        n = self.means.shape[0]
        shapes = {"means": (n, 3), "log_sigma": (n,), "logit_opacity": (n,), "colors": (n, 3)}
        for name, shape in shapes.items():
            if tuple(getattr(self, name).shape) != shape:
                raise ValueError(f"GaussianSet.{name} must be {shape}, got {tuple(getattr(self, name).shape)}")
        if self.features.ndim != 2 or self.features.shape[0] != n:
            raise ValueError(f"GaussianSet.features must be {n}×d, got {tuple(self.features.shape)}")

    @classmethod
    def empty(cls, feature_dim: int, device: str | torch.device = "cpu") -> "GaussianSet":
        z = lambda *s: torch.zeros(*s, dtype=torch.float32, device=device)  # noqa: E731
        return cls(z(0, 3), z(0), z(0), z(0, 3), z(0, feature_dim))

    def __len__(self) -> int:
        return int(self.means.shape[0])

    @property
    def feature_dim(self) -> int:
        return int(self.features.shape[1])

    @property
    def device(self) -> torch.device:
        return self.means.device

    def tensors(self) -> dict[str, Tensor]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def nbytes(self) -> int:
        return sum(t.numel() * t.element_size() for t in self.tensors().values())

    def to(self, device: str | torch.device) -> "GaussianSet":
        return GaussianSet(**{k: v.to(device) for k, v in self.tensors().items()})

    def detach(self) -> "GaussianSet":
        return GaussianSet(**{k: v.detach() for k, v in self.tensors().items()})

    def clone(self) -> "GaussianSet":
        return GaussianSet(**{k: v.detach().clone() for k, v in self.tensors().items()})

    def subset(self, index: Tensor) -> "GaussianSet":
        return GaussianSet(**{k: v[index] for k, v in self.tensors().items()})

    @staticmethod
    def cat(sets: list["GaussianSet"]) -> "GaussianSet":
        if not sets:
            raise ValueError("GaussianSet.cat of nothing")
        return GaussianSet(**{k: torch.cat([getattr(s, k) for s in sets]) for k in FIELDS})

    # -- activations
    def sigma(self) -> Tensor:
        return torch.exp(self.log_sigma)

    def opacity(self) -> Tensor:
        return torch.sigmoid(self.logit_opacity)

    # -- numpy interchange (host / disk)
    def to_numpy(self) -> dict[str, np.ndarray]:
        return {k: v.detach().cpu().numpy() for k, v in self.tensors().items()}

    @classmethod
    def from_numpy(cls, arrays: dict[str, np.ndarray], device: str | torch.device = "cpu") -> "GaussianSet":
        missing = [k for k in FIELDS if k not in arrays]
        if missing:
            raise ValueError(f"Gaussian arrays lack {', '.join(missing)}")
        return cls(**{k: torch.from_numpy(np.ascontiguousarray(arrays[k], np.float32)).to(device) for k in FIELDS})

    def equal(self, other: "GaussianSet") -> bool:
        """Bit-identical parameters."""
        return all(torch.equal(getattr(self, k).cpu(), getattr(other, k).cpu()) for k in FIELDS)
