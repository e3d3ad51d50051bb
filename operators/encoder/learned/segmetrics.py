"""Open-vocabulary segmentation scoring: label pixels by their best prompt, accumulate a
confusion matrix, report mIoU, mAcc and frequency-weighted IoU (as the ATLAS paper's table).

Plain numpy; the evaluation tool (``tools/eval_segmentation.py``) feeds it frames.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from operators.encoder.backends.base import unit


def label_by_prompts(features: np.ndarray, prompt_vecs: np.ndarray, owner: Sequence[int]) -> np.ndarray:
    """…×D features, P×D prompt embeddings, each owned by a class index -> …  class index of the
    most similar prompt (cosine)."""
    f = unit(np.asarray(features, np.float32))
    q = unit(np.asarray(prompt_vecs, np.float32))
    best = (f.reshape(-1, f.shape[-1]) @ q.T).argmax(1)
    return np.asarray(owner, np.int64)[best].reshape(f.shape[:-1])


def class_scores(features: np.ndarray, prompt_vecs: np.ndarray, owner: Sequence[int], n_classes: int) -> np.ndarray:
    """…×K: per class, the best cosine over its prompts (−inf for classes without prompts)."""
    f = unit(np.asarray(features, np.float32))
    cos = f.reshape(-1, f.shape[-1]) @ unit(np.asarray(prompt_vecs, np.float32)).T
    out = np.full((cos.shape[0], n_classes), -np.inf, np.float32)
    own = np.asarray(owner, np.int64)
    for k in np.unique(own):
        out[:, k] = cos[:, own == k].max(1)
    return out.reshape(*f.shape[:-1], n_classes)


class Confusion:
    """K×K counts, rows = ground truth, columns = prediction; labels < 0 are ignored."""

    def __init__(self, n_classes: int) -> None:
        self.k = int(n_classes)
        self.m = np.zeros((self.k, self.k), np.int64)

    def add(self, gt: np.ndarray, pred: np.ndarray, mask: np.ndarray | None = None) -> None:
        gt = np.asarray(gt, np.int64).ravel()
        pred = np.asarray(pred, np.int64).ravel()
        if gt.shape != pred.shape:
            raise ValueError(f"ground truth {gt.shape} and prediction {pred.shape} differ in size")
        keep = (gt >= 0) & (gt < self.k) & (pred >= 0) & (pred < self.k)
        if mask is not None:
            keep &= np.asarray(mask, bool).ravel()
        self.m += np.bincount(gt[keep] * self.k + pred[keep], minlength=self.k * self.k).reshape(self.k, self.k)

    def scores(self, names: Sequence[str] | None = None) -> dict:
        """mIoU, mAcc, fwIoU and pixel accuracy over the classes present in the ground truth."""
        m = self.m.astype(np.float64)
        gt_n = m.sum(1)
        pr_n = m.sum(0)
        tp = np.diag(m)
        present = gt_n > 0
        iou = np.where(present, tp / np.maximum(gt_n + pr_n - tp, 1), np.nan)
        acc = np.where(present, tp / np.maximum(gt_n, 1), np.nan)
        total = gt_n.sum()
        out = {
            "miou": float(np.nanmean(iou)) if present.any() else float("nan"),
            "macc": float(np.nanmean(acc)) if present.any() else float("nan"),
            "fwiou": float(np.nansum(gt_n / max(total, 1) * np.nan_to_num(iou))) if present.any() else float("nan"),
            "pixel_acc": float(tp.sum() / max(total, 1)),
            "pixels": int(total),
            "classes": int(present.sum()),
        }
        if names is not None:
            out["per_class_iou"] = {names[i]: round(float(iou[i]), 4) for i in np.nonzero(present)[0]}
        return out


def prompt_ranking(features: np.ndarray, labels: np.ndarray, prompt_vecs: np.ndarray, owner: Sequence[int],
                   present: Sequence[int]) -> list[tuple[int, int, float]]:
    """For each prompt: (its class, the class whose pixels score highest on it on average,
    among ``present``, and that mean score). ``features`` N×D (unit), ``labels`` N."""
    f = unit(np.asarray(features, np.float32))
    lab = np.asarray(labels, np.int64)
    q = unit(np.asarray(prompt_vecs, np.float32))
    cos = f @ q.T                                     # N×P
    present = [c for c in present if (lab == c).any()]
    means = np.stack([cos[lab == c].mean(0) for c in present])     # C×P
    best = means.argmax(0)
    return [(int(o), int(present[b]), float(means[b, p])) for p, (o, b) in enumerate(zip(owner, best))]
