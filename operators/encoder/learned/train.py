"""LSeg-style training of the dense network on rendered frames.

Each pixel's feature f = unit(z·C + μ) is compared by cosine with the MiniLM embeddings of
every training prompt (class names, descriptions, synonyms; ``prompts.training_prompts``);
logits = cos / τ; the loss is the cross-entropy of the pixel's class, whose probability is
the sum over that class's prompts (several positives per class). A second term pulls f
towards the class's ``sim-labels`` embedding (the normalised mean of its descriptions), so the
relevance thresholds tuned on the oracle keep their meaning. Classes are weighted by
(frequency / mean frequency)^-p, clipped (``TrainConfig.weight_power``, ``weight_clip``; p = 0.7,
[0.2, 10]: with p = 1/2 and a cap of 5 the first runs learned the large surfaces and missed
cushions, lamps and counters entirely). Every product is taken in the d-dimensional code space
(C orthonormal): f·t = (z·Ct + μ·t) / |z·C + μ|.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from . import calibration
from .net import DenseEncoderNet, NetConfig, feature_norm2, prepare_batch
from .prompts import prompt_table

IGNORE = -1


@dataclass
class Targets:
    """Text side of the loss, projected into the code space."""

    classes: tuple[str, ...]          # vocabulary order (operators.encoder.vocabulary.SIM_CLASSES)
    label_map: np.ndarray             # sim class id -> index into ``classes`` (IGNORE for unknown)
    prompt_owner: torch.Tensor        # P: class index of each prompt
    ct: torch.Tensor                  # d×P  C·tᵀ
    mt: torch.Tensor                  # P    μ·t
    ce: torch.Tensor                  # d×K  C·eᵀ of the class embeddings
    me: torch.Tensor                  # K
    cmu: torch.Tensor                 # d    C·μ
    mu2: float
    texts: list[str] = field(default_factory=list)

    @property
    def owner_onehot(self) -> torch.Tensor:
        """P×K: 1 where prompt p belongs to class k."""
        m = getattr(self, "_onehot", None)
        if m is None:
            m = F.one_hot(self.prompt_owner, len(self.classes)).float()
            object.__setattr__(self, "_onehot", m)
        return m

    @classmethod
    def build(cls, classes: Sequence[str], sim_classes: Sequence[str], prompt_vecs: np.ndarray,
              owner: Sequence[int], class_vecs: np.ndarray, mean: np.ndarray, components: np.ndarray,
              texts: Sequence[str] = ()) -> "Targets":
        lm = label_map(classes, sim_classes)
        C = torch.from_numpy(np.asarray(components, np.float32))
        mu = torch.from_numpy(np.asarray(mean, np.float32))
        T = torch.from_numpy(np.asarray(prompt_vecs, np.float32))
        E = torch.from_numpy(np.asarray(class_vecs, np.float32))
        return cls(tuple(classes), lm, torch.tensor(list(owner), dtype=torch.long), C @ T.T, T @ mu, C @ E.T,
                   E @ mu, C @ mu, float(mu @ mu), list(texts))


def label_map(classes: Sequence[str], sim_classes: Sequence[str]) -> np.ndarray:
    """Sim class id -> index into ``classes`` (IGNORE for a class not among them)."""
    idx = {c: i for i, c in enumerate(classes)}
    return np.array([idx.get(c, IGNORE) for c in sim_classes], np.int64)


def build_targets(text_backend, mean: np.ndarray, components: np.ndarray) -> Targets:
    """Targets for the simulator's classes, embedded by a ``sim-labels`` backend's text model."""
    from operators.sim.offline import CLASSES
    from ..vocabulary import SIM_CLASSES
    texts, owner = prompt_table(SIM_CLASSES, "train")
    vecs = text_backend.encode_text(texts).vectors
    cvecs = np.stack([text_backend.class_embedding(c) for c in SIM_CLASSES])
    return Targets.build(SIM_CLASSES, CLASSES, vecs, owner, cvecs, mean, components, texts)


def cosines(z: torch.Tensor, proj: torch.Tensor, offset: torch.Tensor, cmu: torch.Tensor, mu2: float) -> torch.Tensor:
    """z: N×d codes -> N×P cosines with the texts behind ``proj`` (d×P) and ``offset`` (P)."""
    n = feature_norm2(z, cmu, mu2).clamp_min(1e-8).sqrt()
    return (z @ proj + offset) / n[:, None]


def lseg_loss(codes: torch.Tensor, labels: torch.Tensor, tg: Targets, temperature: float = 0.07,
              class_weights: torch.Tensor | None = None, distill: float = 0.5) -> tuple[torch.Tensor, dict]:
    """codes N×d×h×w, labels N×h×w class indices (IGNORE skipped)."""
    z = codes.permute(0, 2, 3, 1).reshape(-1, codes.shape[1])
    y = labels.reshape(-1)
    keep = y != IGNORE
    z, y = z[keep], y[keep]
    logits = cosines(z, tg.ct, tg.mt, tg.cmu, tg.mu2) / temperature                        # N×P
    prob = F.softmax(logits, dim=1) @ tg.owner_onehot                                     # N×K class probabilities
    class_logp = torch.log(prob.gather(1, y[:, None])[:, 0].clamp_min(1e-12))
    w = class_weights[y] if class_weights is not None else torch.ones_like(class_logp)
    ce = -(w * class_logp).sum() / w.sum()
    cos_e = cosines(z, tg.ce, tg.me, tg.cmu, tg.mu2).gather(1, y[:, None])[:, 0]
    dl = (w * (1.0 - cos_e)).sum() / w.sum()
    with torch.no_grad():
        pred = prob.argmax(1)
        acc = float((pred == y).float().mean()) if len(y) else 0.0
    return ce + distill * dl, {"ce": float(ce.detach()), "distill": float(dl.detach()), "acc": acc}


def class_weights(labels: np.ndarray, label_map: np.ndarray, n_classes: int, power: float = 0.7,
                  clip: tuple[float, float] = (0.2, 10.0)) -> np.ndarray:
    """(frequency / mean frequency of the present classes)^-power, clipped; absent classes 1."""
    cls = label_map[labels.reshape(-1)]
    cls = cls[cls >= 0]
    freq = np.bincount(cls, minlength=n_classes).astype(np.float64)
    present = freq > 0
    f = freq / freq[present].mean()
    w = np.where(present, np.clip(np.power(np.maximum(f, 1e-12), -power), *clip), 1.0)
    return w.astype(np.float32)


@dataclass
class TrainConfig:
    steps: int = 1500
    batch: int = 16
    crop: tuple[int, int] = (144, 192)     # H, W in input pixels (multiples of 16)
    lr: float = 3e-3
    weight_decay: float = 1e-4
    temperature: float = 0.07
    distill: float = 0.5
    weight_power: float = 0.7
    weight_clip: tuple[float, float] = (0.2, 10.0)
    seed: int = 0
    log_every: int = 50
    time_budget_s: float = 0.0             # > 0: stop when spent; the schedule follows max(step, time) progress
    rare_crops: float = 0.0                # share of crops around a cell of a uniformly drawn class (crops.py)


def _augment(rgb: torch.Tensor, depth: torch.Tensor, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Colour (brightness, per-channel gain, contrast) and depth (scale noise, dropout) jitter."""
    n = rgb.shape[0]
    x = rgb.float()
    bright = torch.empty(n, 1, 1, 1).uniform_(0.7, 1.3, generator=g)
    gain = torch.empty(n, 1, 1, 3).uniform_(0.9, 1.1, generator=g)
    contrast = torch.empty(n, 1, 1, 1).uniform_(0.7, 1.3, generator=g)
    m = x.mean((1, 2, 3), keepdim=True)
    x = ((x - m) * contrast + m) * bright * gain
    x = x.clamp(0, 255)
    d = depth.float() / 1000.0
    d = d * (1.0 + 0.02 * torch.randn(n, 1, 1, generator=g))
    drop = torch.rand(d.shape, generator=g) < 0.02
    d = d.masked_fill(drop, 0.0)
    return x, d


def batches(data: dict[str, np.ndarray], tg: Targets, cfg: TrainConfig, g: torch.Generator, rng: np.random.Generator):
    """Endless (input, labels) batches of random crops, flips and jitter."""
    from .crops import class_frames, crop_offsets
    from .dataset import STRIDE
    rgb, depth, lab = data["rgb"], data["depth"], data["labels"]
    n, H, W = rgb.shape[:3]
    ch, cw = min(cfg.crop[0], H), min(cfg.crop[1], W)
    lm = torch.from_numpy(tg.label_map)
    index = class_frames(lab, tg.label_map, len(tg.classes)) if cfg.rare_crops > 0 else None
    while True:
        idx, oy, ox = crop_offsets(lab, tg.label_map, index, cfg.batch, (H, W), (ch, cw), STRIDE, cfg.rare_crops, rng)
        r = np.stack([rgb[i, y:y + ch, x:x + cw] for i, y, x in zip(idx, oy, ox)])
        d = np.stack([depth[i, y:y + ch, x:x + cw] for i, y, x in zip(idx, oy, ox)])
        s = STRIDE
        lb = np.stack([lab[i, y // s:(y + ch) // s, x // s:(x + cw) // s] for i, y, x in zip(idx, oy, ox)])
        flip = rng.random(cfg.batch) < 0.5
        r[flip], d[flip], lb[flip] = r[flip][:, :, ::-1], d[flip][:, :, ::-1], lb[flip][:, :, ::-1]
        rt, dt = _augment(torch.from_numpy(np.ascontiguousarray(r)), torch.from_numpy(np.ascontiguousarray(d).astype(np.int32)), g)
        yield rt, dt, lm[torch.from_numpy(np.ascontiguousarray(lb).astype(np.int64))]


def train(data: dict[str, np.ndarray], tg: Targets, net_cfg: NetConfig, cfg: TrainConfig,
          log: Callable[[str], None] | None = None, checkpoint: Callable[[DenseEncoderNet, int], None] | None = None,
          checkpoint_every: int = 250, init: DenseEncoderNet | None = None) -> tuple[DenseEncoderNet, list[dict]]:
    """Train a fresh network (or continue ``init``, whose config must be ``net_cfg``)."""
    torch.manual_seed(cfg.seed)
    g = torch.Generator().manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    net = init if init is not None else DenseEncoderNet(net_cfg)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    warm = max(1, min(100, cfg.steps // 10))
    t0 = time.perf_counter()

    def progress(step: int) -> float:
        p = step / cfg.steps
        if cfg.time_budget_s > 0:
            p = max(p, (time.perf_counter() - t0) / cfg.time_budget_s)
        return min(1.0, p)

    def lr_at(step: int) -> float:
        return cfg.lr * min(1.0, (step + 1) / warm) * 0.5 * (1 + math.cos(math.pi * progress(step)))
    w = torch.from_numpy(class_weights(data["labels"], tg.label_map, len(tg.classes), cfg.weight_power,
                                       cfg.weight_clip))
    history: list[dict] = []
    it = batches(data, tg, cfg, g, rng)
    run = {"loss": 0.0, "acc": 0.0, "n": 0}
    net.train()
    step = 0
    for step in range(cfg.steps):
        if progress(step) >= 1.0:
            break
        for group in opt.param_groups:
            group["lr"] = lr_at(step)
        rgb, depth, labels = next(it)
        x = prepare_batch(rgb, depth, net_cfg.use_depth) if net_cfg.use_depth else prepare_batch(rgb, None, False)
        codes = net(x)
        loss, parts = lseg_loss(codes, labels, tg, cfg.temperature, w, cfg.distill)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        run["loss"] += float(loss.detach())
        run["acc"] += parts["acc"]
        run["n"] += 1
        if (step + 1) % cfg.log_every == 0 or step == cfg.steps - 1:
            h = {"step": step + 1, "loss": run["loss"] / run["n"], "acc": run["acc"] / run["n"],
                 "lr": opt.param_groups[0]["lr"], "s": time.perf_counter() - t0}
            history.append(h)
            run = {"loss": 0.0, "acc": 0.0, "n": 0}
            if log:
                log(f"step {h['step']}/{cfg.steps} loss {h['loss']:.4f} acc {h['acc']:.3f} lr {h['lr']:.2e} "
                    f"{h['s']:.0f} s")
        if checkpoint and (step + 1) % checkpoint_every == 0 and step + 1 < cfg.steps:
            net.eval()
            checkpoint(net, step + 1)
            net.train()
    net.eval()
    if not history or history[-1]["step"] != step + 1:
        if run["n"]:
            history.append({"step": step + 1, "loss": run["loss"] / run["n"], "acc": run["acc"] / run["n"],
                            "lr": opt.param_groups[0]["lr"], "s": time.perf_counter() - t0})
    return net, history


def measure_calibration(net, mean: np.ndarray, components: np.ndarray, data: dict[str, np.ndarray],
                        label_map: np.ndarray, classes: tuple[str, ...], references: np.ndarray, every: int = 4,
                        batch: int = 8) -> calibration.Calibration:
    """Prototypes from every ``every``-th frame of a training cache (``dataset.load``), whose
    labels are sim class ids on the network's output grid; ``label_map`` maps them to ``classes``."""
    C = torch.from_numpy(np.asarray(components, np.float32))
    mu = torch.from_numpy(np.asarray(mean, np.float32))
    sums = np.zeros((len(classes), C.shape[1]), np.float64)
    cells = np.zeros(len(classes), np.int64)
    idx = np.arange(0, len(data["rgb"]), max(1, every))
    lm = np.asarray(label_map)
    net.eval()
    with torch.inference_mode():
        for s in range(0, len(idx), batch):
            b = idx[s:s + batch]
            rgb = torch.from_numpy(np.ascontiguousarray(data["rgb"][b]))
            depth = torch.from_numpy(np.ascontiguousarray(data["depth"][b]).astype(np.int32))
            z = net(prepare_batch(rgb, depth if net.cfg.use_depth else None, net.cfg.use_depth))
            f = torch.nn.functional.normalize(z.permute(0, 2, 3, 1) @ C + mu, dim=-1).numpy()
            lab = lm[np.asarray(data["labels"][b])]
            h, w = f.shape[1:3]
            calibration.accumulate(sums, cells, f, lab[:, :h, :w])
    return calibration.finish(classes, sums, cells, references)


def calibrate(net, data: dict[str, np.ndarray], text_backend, mean: np.ndarray,
              components: np.ndarray) -> calibration.Calibration:
    """The relevance calibration of ``net`` on a training cache, over the simulator's classes,
    against the oracle features a ``sim-labels`` backend's text model gives them."""
    from operators.sim.offline import CLASSES
    from ..vocabulary import SIM_CLASSES
    cvecs = np.stack([text_backend.class_embedding(c) for c in SIM_CLASSES])
    refs = calibration.oracle_references(cvecs, mean, components)
    return measure_calibration(net, mean, components, data, label_map(SIM_CLASSES, CLASSES), tuple(SIM_CLASSES), refs)
