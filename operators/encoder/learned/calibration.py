"""How far the learned encoder's features reach towards a prompt, relative to the oracle's.

The network is trained with a cross-entropy over prompts at a low temperature: it only has to
put a pixel's feature *nearer* its class's texts than the others', not as near as the
``sim-labels`` oracle does (which emits the class's text embedding itself). So its cosines live
on a lower scale: on a default-mission recording its cushion pixels had a calibrated relevance of
0.43 where the oracle's had 0.82, its chair pixels 0.53 against 0.96 for "find a chair". The
judge's and planners' thresholds were set on the oracle's scale and were never reached.

The calibration, measured once on *training* frames (``train.measure_calibration``, run by
``tools/train_encoder.py`` after training or with ``--calibrate``) and
stored in the weights file:

- ``prototypes`` m_c: the mean unit feature of the pixels of class c, so m_c·t is the mean
  cosine of those pixels with any prompt t;
- ``references`` r_c: the oracle's feature of class c in the same basis, unit(decode(compress(e_c))).

For a prompt t the scale is  max_c m_c·t / max_c r_c·t : what the learned features of the class
that best matches t score, over what the oracle's feature of its best class scores. Dividing the
calibrated relevance by it (``TaskEmbedding.relevance_scale``) maps a typical pixel of that class
onto the oracle's value, so one set of thresholds serves both backends. It is a scale, not a
better encoder: the order of pixels, and so every ROC, is unchanged.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SCALE_RANGE = (0.25, 2.0)     # a prompt matching no class can give any ratio: keep it sane
MIN_CELLS = 200               # classes seen on fewer training cells get no prototype


@dataclass(frozen=True)
class Calibration:
    classes: tuple[str, ...]
    prototypes: np.ndarray     # K×D mean unit learned feature per class (zero rows: too few cells)
    references: np.ndarray     # K×D oracle feature per class (unit)
    cells: np.ndarray          # K cells each prototype was averaged over

    def scale(self, task: np.ndarray) -> float:
        """max_c m_c·t / max_c r_c·t over the classes with a prototype, clipped to SCALE_RANGE."""
        t = np.asarray(task, np.float64)
        t = t / max(float(np.linalg.norm(t)), 1e-12)
        ok = self.cells >= MIN_CELLS
        if not ok.any():
            return 1.0
        learned = float((self.prototypes[ok].astype(np.float64) @ t).max())
        oracle = float((self.references[ok].astype(np.float64) @ t).max())
        if oracle <= 1e-6:
            return 1.0
        return float(np.clip(learned / oracle, *SCALE_RANGE))


def accumulate(sums: np.ndarray, cells: np.ndarray, features: np.ndarray, labels: np.ndarray) -> None:
    """Add one frame: ``features`` h×w×D unit learned features, ``labels`` h×w class indices
    (negative: ignored) on the same grid."""
    lab = labels.reshape(-1)
    f = features.reshape(-1, features.shape[-1]).astype(np.float64)
    keep = lab >= 0
    np.add.at(sums, lab[keep], f[keep])
    cells += np.bincount(lab[keep], minlength=len(cells))


def finish(classes: tuple[str, ...], sums: np.ndarray, cells: np.ndarray, references: np.ndarray) -> Calibration:
    proto = np.where(cells[:, None] >= MIN_CELLS, sums / np.maximum(cells, 1)[:, None], 0.0)
    return Calibration(tuple(classes), proto.astype(np.float32), np.asarray(references, np.float32),
                       cells.astype(np.int64))


def oracle_references(class_vectors: np.ndarray, mean: np.ndarray, components: np.ndarray) -> np.ndarray:
    """r_c = unit(decode(compress(e_c))): what a sim-labels pixel of class c carries in this basis."""
    e = np.asarray(class_vectors, np.float64)
    c, mu = np.asarray(components, np.float64), np.asarray(mean, np.float64)
    r = (e - mu) @ c.T @ c + mu
    return (r / np.maximum(np.linalg.norm(r, axis=1, keepdims=True), 1e-12)).astype(np.float32)

