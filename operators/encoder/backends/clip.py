"""``maskclip`` and ``clip-dinoiser``: dense CLIP ViT-B/16 features (512-d) at patch resolution."""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from . import clip_dense, clip_loader
from .base import Backend, DenseFeatures, Frame, TextFeatures


class MaskCLIPBackend(Backend):
    name = "maskclip"

    def __init__(self, weights: str = "", *, random_init: bool = False, quick_gelu: bool | None = None,
                 image_scale: float = 1.0, device: str = "cpu", half: bool = False,
                 prefer_open_clip: bool = True) -> None:
        if image_scale <= 0:
            raise ValueError(f"image_scale must be > 0, got {image_scale}")
        self.loaded = clip_loader.build(weights, random_init=random_init, quick_gelu=quick_gelu,
                                        prefer_open_clip=prefer_open_clip, device=device)
        self.model = self.loaded.model
        self.dtype = torch.float16 if half else torch.float32
        if half:
            self.model = self.model.half()
        self.device = device
        self.image_scale = float(image_scale)
        self.patch = int(self.model.visual.conv1.kernel_size[0])
        self.dim = int(self.model.visual.proj.shape[1])
        self._tokenize = clip_loader.tokenizer(int(self.model.positional_embedding.shape[0]))
        self._text_cache: dict[str, np.ndarray] = {}

    @property
    def stride(self) -> float:
        return self.patch / self.image_scale

    def _dense(self, frame: Frame) -> tuple[torch.Tensor, torch.Tensor | None]:
        if frame.rgb is None:
            raise ValueError(f"the {self.name} backend needs an RGB image")
        image = clip_dense.preprocess(frame.rgb, self.patch, self.image_scale, self.device, self.dtype)
        return clip_dense.maskclip(self.model.visual, image, self._tap_block())

    def _tap_block(self) -> int | None:
        return None

    def _refine(self, feats: torch.Tensor, tap: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor | None]:
        return feats, None

    @torch.inference_mode()
    def encode_image(self, frame: Frame) -> DenseFeatures:
        feats, tap = self._dense(frame)
        feats, objectness = self._refine(feats, tap)
        f = torch.nn.functional.normalize(feats.float(), dim=-1)[0].cpu().numpy()
        obj = None if objectness is None else objectness[0].float().cpu().numpy()
        return DenseFeatures(f, self.name, self.dim, self.stride, objectness=obj)

    @torch.inference_mode()
    def encode_text(self, texts: Sequence[str]) -> TextFeatures:
        texts = tuple(texts)
        missing = [t for t in dict.fromkeys(texts) if t not in self._text_cache]
        if missing:
            tokens = self._tokenize(missing).to(self.device)
            emb = torch.nn.functional.normalize(self.model.encode_text(tokens).float(), dim=-1)
            for t, v in zip(missing, emb.cpu().numpy()):
                self._text_cache[t] = v.astype(np.float32)
        vecs = np.stack([self._text_cache[t] for t in texts]) if texts else np.zeros((0, self.dim), np.float32)
        return TextFeatures(vecs, self.name, self.dim, texts)


class CLIPDINOiserBackend(MaskCLIPBackend):
    name = "clip-dinoiser"

    def __init__(self, weights: str = "", heads: str = "", *, random_init: bool = False,
                 gamma: float = 0.2, **kw) -> None:
        if not heads and not random_init:
            raise FileNotFoundError(
                "clip-dinoiser needs its head weights: set the encoder param clip.heads to a local "
                "file (CLIP-DINOiser's checkpoint, or one saved by "
                "operators.encoder.backends.clip_dense.save_heads); see docs/encoder.md")
        # Check the head file before building the (large) CLIP model, so a typo fails fast.
        loaded_heads = clip_dense.load_heads(heads) if heads else None
        super().__init__(weights, random_init=random_init, **kw)
        width = int(self.model.visual.conv1.out_channels)
        self.heads = loaded_heads if loaded_heads is not None else clip_dense.DinoiserHeads(width).eval()
        if self.heads.obj_proj.in_channels != width:
            raise ValueError(f"{heads}: heads take {self.heads.obj_proj.in_channels}-d features, "
                             f"the CLIP tower gives {width}-d")
        self.heads = self.heads.to(self.device, self.dtype)
        self.gamma = float(gamma)

    def _tap_block(self) -> int | None:
        return clip_dense.DINOISER_BLOCK

    def _refine(self, feats: torch.Tensor, tap: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor | None]:
        corr = self.heads.correlations(tap)
        return clip_dense.guided_pool(feats, corr, self.gamma), self.heads.objectness(tap)
