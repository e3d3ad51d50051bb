"""The dense network, its input preparation and its weights file.

RGB (and optionally metric depth) at 320×240 -> a d-dimensional code per 4×4 pixel cell
(80×60). The code z lives in the coordinates of a PCA basis (mean μ, orthonormal rows C) of
MiniLM's 384-d space; the pixel's language feature is f = unit(z·C + μ). The network itself is
a small encoder-decoder: the frame is averaged down 2× first, three stride-2 stages reach 1/16,
two dilated blocks and a global context vector, then two upsampling stages with skips back to
1/4 of the input.

Weights file (``.npz``): one array per state-dict entry (``w/<name>``), the basis the network
was trained in (``pca_mean``, ``pca_components``) and a JSON ``meta`` (architecture, input size,
text model, training facts), optionally the relevance calibration (``calib_prototypes``,
``calib_references``, ``calib_cells``; :mod:`.calibration`). :func:`load` checks all of it and
names the file in every error.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .calibration import Calibration

FORMAT = "atlas-learned-encoder/1"
MAX_DEPTH = 5.0


@dataclass(frozen=True)
class NetConfig:
    code_dim: int = 24            # PCA dimension of the output code
    # the shipped network's (runs 5 and 6); runs 1-4 had (24, 48, 96) and a 48-channel decoder, grown
    # with learned.widen keeping what they computed
    widths: tuple[int, int, int] = (24, 64, 192)   # channels at 1/4, 1/8, 1/16 of the input
    decoder: int = 80             # channels of the decoder at 1/8
    decoder4: int = 32            # channels of the decoder at 1/4 (the output grid)
    use_depth: bool = True
    width: int = 320              # the frame size it was trained at
    height: int = 240

    @property
    def in_channels(self) -> int:
        return 3 + (2 if self.use_depth else 0)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["widths"] = list(self.widths)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "NetConfig":
        d = dict(d)
        d["widths"] = tuple(int(w) for w in d["widths"])
        return cls(**d)


def _cbr(cin: int, cout: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, padding=dilation, dilation=dilation, bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class DenseEncoderNet(nn.Module):
    """Input N×C×H×W (prepared by :func:`prepare`), output N×d×H/4×W/4 codes."""

    def __init__(self, cfg: NetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        w1, w2, w3 = cfg.widths
        dec = cfg.decoder
        # input is first averaged 2x; the stem's stride 2 brings it to 1/4
        self.stem = nn.Sequential(_cbr(cfg.in_channels + 1, w1, 2), _cbr(w1, w1))       # 1/4
        self.down8 = nn.Sequential(_cbr(w1, w2, 2), _cbr(w2, w2))                       # 1/8
        self.down16 = nn.Sequential(_cbr(w2, w3, 2), _cbr(w3, w3, dilation=2), _cbr(w3, w3, dilation=4))  # 1/16
        self.context = nn.Sequential(nn.Linear(w3, w3), nn.ReLU(inplace=True), nn.Linear(w3, w3))
        self.up8 = nn.Sequential(nn.Conv2d(w3 + w2, dec, 1, bias=False), nn.BatchNorm2d(dec), nn.ReLU(inplace=True),
                                 _cbr(dec, dec))
        d4 = cfg.decoder4
        self.up4 = nn.Sequential(nn.Conv2d(dec + w1, d4, 1, bias=False), nn.BatchNorm2d(d4), nn.ReLU(inplace=True),
                                 _cbr(d4, d4))
        self.head = nn.Conv2d(d4, cfg.code_dim, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.avg_pool2d(x, 2)
        n, _, h, w = x.shape
        rows = torch.linspace(-1.0, 1.0, h, device=x.device, dtype=x.dtype).view(1, 1, h, 1).expand(n, 1, h, w)
        x = torch.cat([x, rows], 1)          # where in the image a pixel is (sky up, floor down)
        f4 = self.stem(x)
        f8 = self.down8(f4)
        f16 = self.down16(f8)
        g = self.context(f16.mean((2, 3)))
        f16 = f16 + g[:, :, None, None]
        u8 = self.up8(torch.cat([F.interpolate(f16, size=f8.shape[2:], mode="bilinear", align_corners=False), f8], 1))
        u4 = self.up4(torch.cat([F.interpolate(u8, size=f4.shape[2:], mode="bilinear", align_corners=False), f4], 1))
        return self.head(u4)


def prepare(rgb: np.ndarray, depth: np.ndarray | None, use_depth: bool) -> torch.Tensor:
    """H×W×3 uint8 (and H×W metres, 0 = none) -> 1×C×H×W float32 network input."""
    x = torch.from_numpy(np.array(rgb, np.uint8)).permute(2, 0, 1).float().div_(255.0).sub_(0.5)
    if use_depth:
        d = np.zeros(rgb.shape[:2], np.float32) if depth is None else np.asarray(depth, np.float32)
        dt = torch.from_numpy(np.array(d, np.float32))
        valid = (dt > 0).float()
        x = torch.cat([x, (dt.clamp(0, MAX_DEPTH) / MAX_DEPTH)[None] - 0.5, valid[None] - 0.5], 0)
    return x[None]


def prepare_batch(rgb: torch.Tensor, depth: torch.Tensor | None, use_depth: bool) -> torch.Tensor:
    """N×H×W×3 uint8 and N×H×W depth (float metres, or uint16 millimetres) tensors -> network input."""
    x = rgb.permute(0, 3, 1, 2).float().div_(255.0).sub_(0.5)
    if use_depth:
        d = depth.float()
        if depth.dtype == torch.int16 or depth.dtype == torch.int32 or depth.dtype == torch.uint16:
            d = d / 1000.0
        valid = (d > 0).float()
        x = torch.cat([x, (d.clamp(0, MAX_DEPTH) / MAX_DEPTH)[:, None] - 0.5, valid[:, None] - 0.5], 1)
    return x


def feature_norm2(z: torch.Tensor, cmu: torch.Tensor, mu2: float) -> torch.Tensor:
    """|z·C + μ|² for codes z (…×d) with C orthonormal: |z|² + 2 z·(Cμ) + |μ|²."""
    return (z * z).sum(-1) + 2.0 * (z @ cmu) + mu2


# ------------------------------------------------------------------ weights file

class WeightsError(ValueError):
    """A weights file that cannot be used; the message names the file and what was expected."""


@dataclass
class Loaded:
    net: DenseEncoderNet
    cfg: NetConfig
    mean: np.ndarray              # D
    components: np.ndarray        # d×D
    meta: dict[str, Any]
    calibration: Calibration | None = None


def save(path: str | Path, net: DenseEncoderNet, mean: np.ndarray, components: np.ndarray,
         meta: dict[str, Any], calibration: Calibration | None = None) -> None:
    m = dict(meta)
    m.update(format=FORMAT, config=net.cfg.to_json(), full_dim=int(components.shape[1]))
    arrays = {f"w/{k}": v.detach().cpu().numpy() for k, v in net.state_dict().items()}
    if calibration is not None:
        m["calibration_classes"] = list(calibration.classes)
        arrays |= {"calib_prototypes": calibration.prototypes, "calib_references": calibration.references,
                   "calib_cells": calibration.cells}
    np.savez_compressed(str(path), pca_mean=np.asarray(mean, np.float32),
                        pca_components=np.asarray(components, np.float32),
                        meta=np.array(json.dumps(m)), **arrays)


def load(path: str | Path, expect_dim: int | None = None) -> Loaded:
    """Load and check a weights file; ``expect_dim`` is the text model's embedding size."""
    p = Path(path)
    if not p.is_file():
        raise WeightsError(f"learned encoder weights not found: {p} (expected an .npz made by tools/train_encoder.py)")
    try:
        z = np.load(str(p), allow_pickle=False)
        files = set(z.files)
    except Exception as e:  # zip/npz errors come in many types
        raise WeightsError(f"{p}: not a readable .npz weights file ({type(e).__name__}: {e})") from None
    with z:
        missing = {"meta", "pca_mean", "pca_components"} - files
        if missing:
            raise WeightsError(f"{p}: not a learned-encoder weights file (missing {sorted(missing)})")
        try:
            meta = json.loads(str(z["meta"]))
            cfg = NetConfig.from_json(meta["config"])
        except Exception as e:
            raise WeightsError(f"{p}: unreadable meta/config ({type(e).__name__}: {e})") from None
        if meta.get("format") != FORMAT:
            raise WeightsError(f"{p}: format {meta.get('format')!r}, expected {FORMAT!r}")
        mean = z["pca_mean"].astype(np.float32)
        comps = z["pca_components"].astype(np.float32)
        if comps.ndim != 2 or mean.shape != (comps.shape[1],) or comps.shape[0] != cfg.code_dim:
            raise WeightsError(f"{p}: PCA basis of shape {comps.shape} / mean {mean.shape} does not fit a "
                               f"{cfg.code_dim}-d code")
        if expect_dim is not None and comps.shape[1] != expect_dim:
            raise WeightsError(f"{p}: weights are for {comps.shape[1]}-d text embeddings, the text model gives "
                               f"{expect_dim}-d (expected weights trained for {expect_dim}-d)")
        net = DenseEncoderNet(cfg)
        want = net.state_dict()
        state = {}
        for k, v in want.items():
            key = f"w/{k}"
            if key not in files:
                raise WeightsError(f"{p}: tensor {k!r} missing (file does not match the network in its config)")
            a = z[key]
            if tuple(a.shape) != tuple(v.shape):
                raise WeightsError(f"{p}: tensor {k!r} has shape {tuple(a.shape)}, expected {tuple(v.shape)}")
            if a.dtype.kind == "f" and not np.isfinite(a).all():
                raise WeightsError(f"{p}: tensor {k!r} holds NaN/inf values")
            state[k] = torch.from_numpy(np.array(a))
        net.load_state_dict(state)
        calib = _calibration(p, z, files, meta, int(comps.shape[1]))
    net.eval()
    return Loaded(net, cfg, mean, comps, meta, calib)


def _calibration(p: Path, z, files: set[str], meta: dict[str, Any], full_dim: int) -> Calibration | None:
    names = ("calib_prototypes", "calib_references", "calib_cells")
    if not any(n in files for n in names):
        return None
    classes = tuple(meta.get("calibration_classes") or ())
    if not all(n in files for n in names) or not classes:
        raise WeightsError(f"{p}: incomplete relevance calibration (needs {', '.join(names)} and "
                           "meta.calibration_classes)")
    proto, ref, cells = (np.array(z[n]) for n in names)
    k = len(classes)
    if proto.shape != (k, full_dim) or ref.shape != (k, full_dim) or cells.shape != (k,):
        raise WeightsError(f"{p}: relevance calibration of shapes {proto.shape}, {ref.shape}, {cells.shape}; "
                           f"expected ({k}, {full_dim}), ({k}, {full_dim}), ({k},)")
    if not (np.isfinite(proto).all() and np.isfinite(ref).all()):
        raise WeightsError(f"{p}: relevance calibration holds NaN/inf values")
    return Calibration(classes, proto.astype(np.float32), ref.astype(np.float32), cells.astype(np.int64))
