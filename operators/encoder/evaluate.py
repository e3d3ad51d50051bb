"""How well relevance picks out the right sim class for a task — the measurement behind the
default relevance mode and temperature (``atlas-flow relevance --catalogue``)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from operators.common.relevance import relevance

from . import vocabulary as V
from .tasks import class_features, task_space

# The background of every simulated view is "sky" (through doors and windows indoors too).
WORLDS: dict[str, tuple[str, ...]] = {"indoor": V.INDOOR_CLASSES + ("sky",), "outdoor": V.OUTDOOR_CLASSES}

# The simulator's task catalogue (operators/sim/groundtruth.py: TASKS; region targets as the
# classes that make them: "outside" -> door or sky, "kitchen" -> counter or fridge) and the
# issue's own examples: prompt -> (world, classes that count as the answer).
CATALOGUE: dict[str, tuple[str, tuple[str, ...]]] = {
    "find cushions": ("indoor", ("cushion",)),
    "find plants": ("indoor", ("plant",)),
    "exit the building": ("indoor", ("door", "sky")),
    "find the tv": ("indoor", ("tv",)),
    "find the refrigerator": ("indoor", ("refrigerator",)),
    "find a bed": ("indoor", ("bed",)),
    "find a couch": ("indoor", ("couch",)),
    "find a chair": ("indoor", ("chair",)),
    "find a table": ("indoor", ("table",)),
    "find a shelf": ("indoor", ("shelf",)),
    "find the kitchen": ("indoor", ("counter", "refrigerator")),
    "a place to sit": ("indoor", ("couch", "chair")),
    "find the parking lot": ("outdoor", ("parking lot",)),
    "parking lot": ("outdoor", ("parking lot",)),
    "navigate to the entrance of the pier": ("outdoor", ("pier entrance",)),
    "inspect road blockage": ("outdoor", ("traffic cone", "barrier")),
    "find white minivan": ("outdoor", ("minivan",)),
    "find the white minivan": ("outdoor", ("minivan",)),
    "find river near road": ("outdoor", ("river",)),
    "find boardwalk near road": ("outdoor", ("boardwalk",)),
    "find a bench": ("outdoor", ("bench",)),
    "find the entrance of a building": ("outdoor", ("entrance",)),
    "find a tree": ("outdoor", ("tree",)),
}

# Prompts not looked at while writing the class descriptions: a check that they generalise.
HELD_OUT: dict[str, tuple[str, tuple[str, ...]]] = {
    "somewhere to sleep": ("indoor", ("bed",)),
    "watch television": ("indoor", ("tv",)),
    "get a cold drink": ("indoor", ("refrigerator",)),
    "find a sofa": ("indoor", ("couch",)),
    "find the bookshelf": ("indoor", ("shelf",)),
    "turn on the light": ("indoor", ("lamp",)),
    "wipe the kitchen worktop": ("indoor", ("counter",)),
    "walk on the sidewalk": ("outdoor", ("pavement",)),
    "sit on a bench by the river": ("outdoor", ("bench",)),
    "find a car": ("outdoor", ("car", "minivan")),
    "where can I park": ("outdoor", ("parking lot",)),
    "find a shrub": ("outdoor", ("bush",)),
    "go along the boardwalk by the water": ("outdoor", ("boardwalk",)),
}


@dataclass(frozen=True)
class Ranking:
    prompt: str
    world: str
    targets: tuple[str, ...]
    scores: dict[str, float]

    @property
    def order(self) -> list[str]:
        return sorted(self.scores, key=self.scores.get, reverse=True)

    @property
    def correct(self) -> bool:
        return self.order[0] in self.targets

    @property
    def gap(self) -> float:
        """Best target score minus best non-target score (> 0: ranked first)."""
        t = max(self.scores[c] for c in self.targets)
        o = max(v for c, v in self.scores.items() if c not in self.targets)
        return t - o


def rank(prompts: Mapping[str, tuple[str, tuple[str, ...]]], mode: str, temperature: float,
         worlds: Mapping[str, Sequence[str]] = WORLDS, all_classes: bool = False) -> list[Ranking]:
    """Scores of the classes of each prompt's world (or of every class) through the pipeline."""
    out = []
    for prompt, (world, targets) in prompts.items():
        classes = tuple(V.SIM_CLASSES) if all_classes else tuple(worlds[world])
        scores = relevance(class_features(classes), task_space(prompt), mode, temperature)
        out.append(Ranking(prompt, "all" if all_classes else world, targets,
                           {c: float(s) for c, s in zip(classes, scores)}))
    return out


def pooled_auc(rankings: Sequence[Ranking]) -> float:
    """ROC AUC of target vs non-target scores pooled over all prompts: 1 when one threshold
    separates every prompt's target from everything else, whatever the prompt."""
    pos = np.array([s for r in rankings for c, s in r.scores.items() if c in r.targets])
    neg = np.array([s for r in rankings for c, s in r.scores.items() if c not in r.targets])
    greater = (pos[:, None] > neg[None, :]).sum() + 0.5 * (pos[:, None] == neg[None, :]).sum()
    return float(greater / (len(pos) * len(neg)))


def best_threshold(rankings: Sequence[Ranking]) -> tuple[float, float]:
    """The one score threshold that best separates targets from non-targets over all prompts
    (max balanced accuracy), and that balanced accuracy — a starting point for judge and
    planner thresholds in this mode."""
    pos = np.array([s for r in rankings for c, s in r.scores.items() if c in r.targets])
    neg = np.array([s for r in rankings for c, s in r.scores.items() if c not in r.targets])
    cands = np.unique(np.concatenate([pos, neg]))
    cuts = (cands[:-1] + cands[1:]) / 2 if len(cands) > 1 else cands
    bal = [((pos > t).mean() + (neg <= t).mean()) / 2 for t in cuts]
    i = int(np.argmax(bal))
    return float(cuts[i]), float(bal[i])


def summary(rankings: Sequence[Ranking]) -> dict[str, float]:
    thr, bal = best_threshold(rankings)
    return {"top1": float(np.mean([r.correct for r in rankings])),
            "mean_gap": float(np.mean([r.gap for r in rankings])),
            "pooled_auc": pooled_auc(rankings),
            "threshold": thr, "balanced_accuracy": bal}


def compare(modes: Sequence[tuple[str, float]] = (("cosine", 1.0), ("pairwise", 1.0), ("pairwise", 3.0),
                                                   ("pairwise", 10.0), ("pairwise", 30.0), ("pairwise", 100.0)),
            prompts: Mapping[str, tuple[str, tuple[str, ...]]] = CATALOGUE,
            all_classes: bool = False) -> list[dict]:
    rows = []
    for mode, temp in modes:
        s = summary(rank(prompts, mode, temp, all_classes=all_classes))
        rows.append({"mode": mode, "temperature": temp if mode == "pairwise" else None, **s})
    return rows


# ------------------------------------------------------------------ on rendered frames

@dataclass(frozen=True)
class View:
    """A simulated frame looking at a task's target."""

    prompt: str
    targets: tuple[str, ...]
    labels: np.ndarray            # H×W class ids
    classes: tuple[str, ...]


def _auc(pos: np.ndarray, neg: np.ndarray) -> float:
    """ROC AUC by ranks (ties count half)."""
    from scipy.stats import rankdata
    r = rankdata(np.concatenate([pos, neg]))
    return float((r[:len(pos)].sum() - len(pos) * (len(pos) + 1) / 2) / (len(pos) * len(neg)))


def frame_summary(views: Sequence[View], mode: str, temperature: float) -> dict[str, float]:
    """Per view: is the class with the highest mean relevance (over the cells it covers) a
    target; and, pooled over all views' cells, how well one threshold separates target cells
    from the rest (pixel AUC) — the judge's question."""
    from .backends import Frame
    from .tasks import encoder
    core = encoder()
    stride = core.backend.stride
    hits, pos, neg, per_view = [], [], [], []
    for v in views:
        z = core.features(Frame(labels=v.labels, classes=v.classes))
        score = relevance(z, task_space(v.prompt), mode, temperature)
        h, w = v.labels.shape
        lab = v.labels[: h - h % stride, : w - w % stride]
        blocks = lab.reshape(h // stride, stride, w // stride, stride).transpose(0, 2, 1, 3).reshape(
            h // stride, w // stride, -1)
        cells = np.apply_along_axis(lambda b: np.bincount(b).argmax(), -1, blocks)
        is_t = np.isin(cells, [i for i, c in enumerate(v.classes) if c in v.targets])
        means = {c: score[cells == c].mean() for c in np.unique(cells)}
        hits.append(v.classes[max(means, key=means.get)] in v.targets)
        pos.append(score[is_t])
        neg.append(score[~is_t])
        per_view.append(_auc(score[is_t], score[~is_t]))
    return {"views": len(views), "top1": float(np.mean(hits)),
            "pixel_auc": _auc(np.concatenate(pos), np.concatenate(neg)),
            "mean_view_auc": float(np.mean(per_view))}
