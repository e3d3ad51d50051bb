"""Dense language-feature backends, by name: ``learned`` (our network, the default),
``sim-labels`` (ground-truth labels: the oracle), ``maskclip``, ``clip-dinoiser``. Imports are
lazy: the CLIP towers need torch and the sentence model needs sentence-transformers, and a
process uses only some of them."""
from __future__ import annotations

from typing import Any

from .base import Backend, DenseFeatures, Frame, TextFeatures, unit

BACKENDS = ("learned", "sim-labels", "maskclip", "clip-dinoiser")


def make_backend(name: str, **options: Any) -> Backend:
    """Build a backend; ``options`` are the keyword arguments of its class."""
    if name == "learned":
        from .learned import LearnedBackend
        return LearnedBackend(**options)
    if name == "sim-labels":
        from .sim_labels import SimLabelsBackend
        return SimLabelsBackend(**options)
    if name == "maskclip":
        from .clip import MaskCLIPBackend
        return MaskCLIPBackend(**options)
    if name == "clip-dinoiser":
        from .clip import CLIPDINOiserBackend
        return CLIPDINOiserBackend(**options)
    raise ValueError(f"unknown encoder backend {name!r} (one of {', '.join(BACKENDS)})")


__all__ = ["BACKENDS", "Backend", "DenseFeatures", "Frame", "TextFeatures", "make_backend", "unit"]
