"""Dense language features (backends ``sim-labels``, ``maskclip``, ``clip-dinoiser``) and their
PCA compression; the node is ``operators.encoder:FeatureEncoder``. See docs/encoder.md."""
from __future__ import annotations

from typing import Any


def __getattr__(name: str) -> Any:
    # Lazy, so that importing a submodule (vocabulary, pca) does not import the operator API.
    if name == "FeatureEncoder":
        from .operator import FeatureEncoder
        return FeatureEncoder
    raise AttributeError(name)


__all__ = ["FeatureEncoder"]
