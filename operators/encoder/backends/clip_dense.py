"""Dense CLIP features: MaskCLIP and the CLIP-DINOiser heads.

MaskCLIP (Zhou et al., "Extract Free Dense Labels from CLIP"): in the last transformer block
the query-key attention is dropped and each patch keeps only its own value path — value
projection, output projection, the residual and the MLP — then ``ln_post`` and the visual
projection give a 512-d feature per patch in CLIP's joint space.

CLIP-DINOiser (Wysoczańska et al., ECCV 2024) adds two single convolutions on an earlier
block's 768-d features (the output of ``ln_2`` in block -3): a 3×3 conv to 256-d whose cosine
correlations, thresholded at γ, weight an average of the MaskCLIP features over the image
(DINO-like grouping learned from CLIP itself), and a 1×1 "background" conv giving per-patch
objectness (distilled from FOUND).

Every function here reads the towers' parameters by their open_clip names, so it runs on
open_clip's model and on :mod:`.clip_model` alike.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

OPENAI_MEAN = (0.48145466, 0.4578275, 0.40821073)
OPENAI_STD = (0.26862954, 0.26130258, 0.27577711)
DINOISER_BLOCK = -3     # block whose ln_2 output feeds the heads


def preprocess(rgb: np.ndarray, patch: int = 16, scale: float = 1.0,
               device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """H×W×3 uint8 -> 1×3×H'×W' normalised tensor, H', W' multiples of ``patch`` (black padding
    at the bottom/right, as CLIP-DINOiser pads)."""
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb must be H×W×3, got shape {rgb.shape}")
    x = torch.tensor(np.asarray(rgb), device=device).permute(2, 0, 1)[None].float() / 255.0
    if scale != 1.0:
        h, w = x.shape[-2:]
        x = F.interpolate(x, size=(max(1, round(h * scale)), max(1, round(w * scale))),
                          mode="bilinear", align_corners=False, antialias=scale < 1.0)
    h, w = x.shape[-2:]
    x = F.pad(x, (0, (-w) % patch, 0, (-h) % patch), value=0.0)
    mean = torch.tensor(OPENAI_MEAN, device=device).view(1, 3, 1, 1)
    std = torch.tensor(OPENAI_STD, device=device).view(1, 3, 1, 1)
    return ((x - mean) / std).to(dtype)


def interpolate_positions(pos: torch.Tensor, gh: int, gw: int) -> torch.Tensor:
    """Positional embedding (1+g²)×C resized bicubically to the (gh, gw) patch grid."""
    g = int(round((pos.shape[0] - 1) ** 0.5))
    if g * g != pos.shape[0] - 1:
        raise ValueError(f"positional embedding of {pos.shape[0]} rows is not 1 + a square grid")
    if (gh, gw) == (g, g):
        return pos
    grid = pos[1:].reshape(1, g, g, -1).permute(0, 3, 1, 2).float()
    grid = F.interpolate(grid, size=(gh, gw), mode="bicubic", align_corners=False)
    return torch.cat([pos[:1], grid.permute(0, 2, 3, 1).reshape(gh * gw, -1).to(pos.dtype)])


def _identity_if_none(block: nn.Module, name: str):
    m = getattr(block, name, None)
    return m if m is not None else (lambda t: t)


def _attention(block: nn.Module, x: torch.Tensor) -> torch.Tensor:
    attn = block.attn
    b, n, c = x.shape
    q, k, v = F.linear(x, attn.in_proj_weight, attn.in_proj_bias).chunk(3, dim=-1)
    shape = (b, n, attn.num_heads, c // attn.num_heads)
    q, k, v = (t.reshape(shape).transpose(1, 2) for t in (q, k, v))
    y = F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(b, n, c)
    return attn.out_proj(y)


def block_forward(block: nn.Module, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """One standard block (batch-first); also returns its ``ln_2`` output (the DINOiser tap)."""
    x = x + _identity_if_none(block, "ls_1")(_attention(block, block.ln_1(x)))
    h = block.ln_2(x)
    return x + _identity_if_none(block, "ls_2")(block.mlp(h)), h


def value_path(block: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """The MaskCLIP last block: each token's value, no mixing between tokens."""
    width = x.shape[-1]
    w_v = block.attn.in_proj_weight[2 * width:]
    b_v = block.attn.in_proj_bias[2 * width:] if block.attn.in_proj_bias is not None else None
    v = block.attn.out_proj(F.linear(block.ln_1(x), w_v, b_v))
    x = x + _identity_if_none(block, "ls_1")(v)
    return x + _identity_if_none(block, "ls_2")(block.mlp(block.ln_2(x)))


def maskclip(visual: nn.Module, image: torch.Tensor, tap_block: int | None = None
             ) -> tuple[torch.Tensor, torch.Tensor | None]:
    """MaskCLIP features B×gh×gw×E (unnormalised, joint space) of a normalised image batch
    whose sides are multiples of the patch size, and optionally the ``ln_2`` output of block
    ``tap_block`` as B×C×gh×gw (class token dropped)."""
    x = visual.conv1(image.to(visual.conv1.weight.dtype))
    b, c, gh, gw = x.shape
    x = x.flatten(2).transpose(1, 2)
    cls = visual.class_embedding.to(x.dtype).expand(b, 1, -1)
    x = torch.cat([cls, x], dim=1) + interpolate_positions(visual.positional_embedding, gh, gw).to(x.dtype)
    x = visual.ln_pre(x)
    blocks = visual.transformer.resblocks
    tap_index = None if tap_block is None else tap_block % len(blocks)
    if tap_index == len(blocks) - 1:
        raise ValueError("the tap block must come before the last block")
    tap = None
    for i, block in enumerate(blocks[:-1]):
        x, h = block_forward(block, x)
        if i == tap_index:
            tap = h[:, 1:].transpose(1, 2).reshape(b, c, gh, gw)
    x = visual.ln_post(value_path(blocks[-1], x))[:, 1:]
    feats = (x @ visual.proj).reshape(b, gh, gw, -1)
    return feats, tap


class DinoiserHeads(nn.Module):
    """The two trained convolutions of CLIP-DINOiser (key names as in its checkpoints)."""

    def __init__(self, in_dim: int = 768, corr_dim: int = 256, kernel: int = 3) -> None:
        super().__init__()
        self.obj_proj = nn.Conv2d(in_dim, corr_dim, kernel, padding=kernel // 2, padding_mode="replicate")
        self.bkg_decoder = nn.Conv2d(in_dim, 1, 1)

    def correlations(self, tap: torch.Tensor) -> torch.Tensor:
        """B×N×N cosine similarity of the projected patches (N = gh·gw)."""
        p = F.normalize(self.obj_proj(tap).flatten(2), dim=1)
        return p.transpose(1, 2) @ p

    def objectness(self, tap: torch.Tensor) -> torch.Tensor:
        """B×gh×gw in (0, 1): probability that a patch belongs to a salient object."""
        return torch.sigmoid(self.bkg_decoder(F.normalize(tap, dim=1)))[:, 0]


def guided_pool(feats: torch.Tensor, corr: torch.Tensor, gamma: float) -> torch.Tensor:
    """Each patch's feature replaced by the correlation-weighted mean of all patches' features,
    correlations under ``gamma`` cut to zero (B×gh×gw×E in, same out)."""
    b, gh, gw, e = feats.shape
    w = torch.where(corr < gamma, torch.zeros_like(corr), corr)
    pooled = w @ feats.reshape(b, gh * gw, e)
    return (pooled / (w.sum(-1, keepdim=True) + 1e-6)).reshape(b, gh, gw, e)


_HEAD_KEYS = ("obj_proj.weight", "obj_proj.bias", "bkg_decoder.weight", "bkg_decoder.bias")


def save_heads(heads: DinoiserHeads, path: str | Path) -> None:
    torch.save({"state_dict": heads.state_dict(), "format": "atlas-flow/clip-dinoiser-heads/1"}, str(path))


def load_heads(path: str | Path) -> DinoiserHeads:
    """Heads from a checkpoint: ours, or CLIP-DINOiser's own (the four head tensors are picked
    out by name, whatever prefix or nesting the file uses)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"CLIP-DINOiser head weights not found: {p}")
    raw = torch.load(str(p), map_location="cpu", weights_only=True)
    flat = _flatten(raw)
    found = {}
    for key in _HEAD_KEYS:
        hits = [v for k, v in flat.items() if k == key or k.endswith("." + key)]
        if len(hits) != 1:
            raise ValueError(f"{p}: expected one tensor named *{key}, found {len(hits)} "
                             f"(keys: {sorted(flat)[:8]}...)")
        found[key] = hits[0]
    w = found["obj_proj.weight"]
    heads = DinoiserHeads(in_dim=w.shape[1], corr_dim=w.shape[0], kernel=w.shape[-1])
    heads.load_state_dict(found, strict=True)
    return heads.eval()


def _flatten(obj, prefix: str = "") -> dict[str, torch.Tensor]:
    out: dict[str, torch.Tensor] = {}
    if isinstance(obj, torch.Tensor):
        out[prefix] = obj
    elif isinstance(obj, dict):
        for k, v in obj.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    return out
