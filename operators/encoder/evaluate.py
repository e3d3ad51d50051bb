"""How well relevance picks out the right sim class for a task — the measurement behind the
default relevance mode and temperature (``atlas-flow relevance --catalogue``)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from operators.common.relevance import relevance

from . import vocabulary as V
from .tasks import class_features, task_space

WORLDS: dict[str, tuple[str, ...]] = {"indoor": V.INDOOR_CLASSES, "outdoor": V.OUTDOOR_CLASSES}

# The task catalogue: prompt -> (world, classes that count as the answer).
CATALOGUE: dict[str, tuple[str, tuple[str, ...]]] = {
    "find cushions": ("indoor", ("cushion",)),
    "a place to sit": ("indoor", ("couch", "chair")),
    "find plants": ("indoor", ("plant",)),
    "exit the building": ("indoor", ("door",)),
    "find the parking lot": ("outdoor", ("parking lot",)),
    "parking lot": ("outdoor", ("parking lot",)),
    "navigate to the entrance of the pier": ("outdoor", ("pier", "entrance")),
    "find the white minivan": ("outdoor", ("minivan",)),
}

# Prompts not looked at while writing the class descriptions: a check that they generalise.
HELD_OUT: dict[str, tuple[str, tuple[str, ...]]] = {
    "somewhere to sleep": ("indoor", ("bed",)),
    "watch television": ("indoor", ("tv",)),
    "get a cold drink": ("indoor", ("refrigerator",)),
    "find a sofa": ("indoor", ("couch",)),
    "find the bookshelf": ("indoor", ("shelf",)),
    "walk on the sidewalk": ("outdoor", ("pavement",)),
    "sit on a bench by the river": ("outdoor", ("bench",)),
    "go to the boardwalk": ("outdoor", ("boardwalk",)),
    "inspect the road blockage": ("outdoor", ("barrier", "cone")),
    "find a car": ("outdoor", ("car", "minivan")),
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


def summary(rankings: Sequence[Ranking]) -> dict[str, float]:
    return {"top1": float(np.mean([r.correct for r in rankings])),
            "mean_gap": float(np.mean([r.gap for r in rankings])),
            "pooled_auc": pooled_auc(rankings)}


def compare(modes: Sequence[tuple[str, float]] = (("cosine", 1.0), ("pairwise", 1.0), ("pairwise", 3.0),
                                                   ("pairwise", 10.0), ("pairwise", 30.0), ("pairwise", 100.0)),
            prompts: Mapping[str, tuple[str, tuple[str, ...]]] = CATALOGUE,
            all_classes: bool = False) -> list[dict]:
    rows = []
    for mode, temp in modes:
        s = summary(rank(prompts, mode, temp, all_classes=all_classes))
        rows.append({"mode": mode, "temperature": temp if mode == "pairwise" else None, **s})
    return rows
