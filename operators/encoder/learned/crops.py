"""Where the training crops go: uniformly over the frame, or around a cell of a class drawn
uniformly among the vocabulary (rare-class crops).

Why: the loss already weights rare classes up (``TrainConfig.weight_power``), but a weight
only scales the few cells that a uniform crop happens to hold — a lamp or a traffic cone is in
well under 1 % of the cells, so the network sees few *different* lamps per step. Drawing some
crops around a cell of a class chosen uniformly shows it every class as often, each time a new
instance, at the price of showing the large surfaces a little less.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ALIGN = 16  # crop offsets in input pixels stay multiples of this (the network's coarsest stride)


@dataclass(frozen=True)
class ClassFrames:
    """For each vocabulary class, the frames that hold at least ``min_cells`` of its cells."""

    frames: tuple[np.ndarray, ...]  # per class: frame indices (empty: the class is not in the data)

    @property
    def present(self) -> np.ndarray:
        """Indices of the classes some frame holds."""
        return np.array([k for k, f in enumerate(self.frames) if len(f)], np.int64)


def class_frames(
    labels: np.ndarray, label_map: np.ndarray, n_classes: int, min_cells: int = 4, chunk: int = 512
) -> ClassFrames:
    """``labels``: N×h×w sim class ids on the output grid; ``label_map``: sim id -> vocabulary
    index (negative: ignored)."""
    lm = np.asarray(label_map)
    n_sim = len(lm)
    hits: list[list[np.ndarray]] = [[] for _ in range(n_classes)]
    for s in range(0, len(labels), chunk):
        lab = np.asarray(labels[s : s + chunk]).reshape(-1, labels.shape[1] * labels.shape[2]).astype(np.int64)
        rows = np.arange(len(lab))[:, None] * n_sim
        counts = np.bincount((lab + rows).ravel(), minlength=len(lab) * n_sim).reshape(len(lab), n_sim)
        per_class = np.zeros((len(lab), n_classes), np.int64)
        for sim_id, k in enumerate(lm):
            if k >= 0:
                per_class[:, k] += counts[:, sim_id]
        for k in range(n_classes):
            idx = np.nonzero(per_class[:, k] >= min_cells)[0]
            if len(idx):
                hits[k].append(idx + s)
    return ClassFrames(tuple(np.concatenate(h) if h else np.zeros(0, np.int64) for h in hits))


def crop_offsets(
    labels: np.ndarray,
    label_map: np.ndarray,
    index: ClassFrames | None,
    n: int,
    frame_hw: tuple[int, int],
    crop_hw: tuple[int, int],
    stride: int,
    rare_share: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` crops (frame index, top, left in input pixels, multiples of ``ALIGN``): a share
    ``rare_share`` of them around a cell of a class drawn uniformly among those present, the
    rest uniform over the frames and positions."""
    H, W = frame_hw
    ch, cw = crop_hw
    max_y, max_x = (H - ch) // ALIGN, (W - cw) // ALIGN
    idx = rng.integers(0, len(labels), n)
    oy = rng.integers(0, max_y + 1, n) * ALIGN
    ox = rng.integers(0, max_x + 1, n) * ALIGN
    present = index.present if index is not None else np.zeros(0, np.int64)
    if not len(present) or rare_share <= 0:
        return idx, oy, ox
    lm = np.asarray(label_map)
    for j in np.nonzero(rng.random(n) < rare_share)[0]:
        k = int(rng.choice(present))
        i = int(rng.choice(index.frames[k]))
        cells = np.argwhere(lm[np.asarray(labels[i])] == k)
        cy, cx = cells[rng.integers(len(cells))] * stride + stride // 2
        # the cell lands anywhere in the crop but its outer ALIGN-wide margin
        uy = rng.integers(ALIGN, max(ALIGN + 1, ch - ALIGN))
        ux = rng.integers(ALIGN, max(ALIGN + 1, cw - ALIGN))
        idx[j] = i
        oy[j] = int(np.clip((cy - uy) // ALIGN, 0, max_y)) * ALIGN
        ox[j] = int(np.clip((cx - ux) // ALIGN, 0, max_x)) * ALIGN
    return idx, oy, ox
