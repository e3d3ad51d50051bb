"""What the judge saw hot beyond its range: places to go closer to.

The judge scores the pixels out to its ``look_depth`` (3 m) but says "yes" only for a match
within ``max_depth`` (1 m).  A frame whose best match lies between the two carries that match's
world position (``Verdict.sighting``).  The mapped relevance the planner targets otherwise is
coarser: at a couch with a cushion on it, the robot reached the couch's cluster, stood 1.2–1.4 m
from the cushion with the judge seeing it hot (0.83–0.89) just beyond its range, and moved on
(indoor-1 report seeds 7 and 10, session 14).

A sighting counts once ``frames`` of them, the newest within ``ttl_s``, lie within ``cluster_m``
of each other (one hot frame can be noise); the planner then treats the place as a target of the
top tier (the judge's own threshold is above the planner's target tier).  Plain Python: times in
seconds, points in the planner's world frame.
"""
from __future__ import annotations

from collections.abc import Callable

import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Sighting:
    x: float
    y: float
    score: float          # the judge's relevance there (calibrated)
    seen_s: float         # when the newest frame of the group saw it
    frames: int           # how many recent frames saw it within cluster_m


@dataclass
class Sightings:
    ttl_s: float = 20.0
    frames: int = 2
    cluster_m: float = 0.5
    recent: list[tuple[float, float, float, float]] = field(default_factory=list)   # (t, x, y, score)

    def reset(self) -> None:
        self.recent.clear()

    def add(self, now: float, x: float, y: float, score: float) -> None:
        self.recent.append((now, float(x), float(y), float(score)))
        self._forget(now)

    def _forget(self, now: float) -> None:
        self.recent = [s for s in self.recent if now - s[0] <= self.ttl_s]

    def best(self, now: float, excluded: list[tuple], robot: tuple[float, float] | None = None,
             distance_scale_m: float = 20.0, keep: Callable[[float, float, float], bool] | None = None
             ) -> Sighting | None:
        """The best-supported place seen (score weighted by ``exp(-distance / scale)`` from
        ``robot``), outside every ``excluded`` (x, y, radius, ...) disc and, with ``keep``, one that
        ``keep(x, y, score)`` accepts; None when none has ``frames`` sightings.  An excluded disc with
        a fourth number (a place visited for an association, :meth:`GlobalPlannerCore._excluded`)
        excludes only sightings scoring below it."""
        self._forget(now)
        best: tuple[float, Sighting] | None = None
        for t, x, y, score in self.recent:
            if any(math.hypot(x - e[0], y - e[1]) <= e[2] and not (len(e) > 3 and score >= e[3]) for e in excluded):
                continue
            group = [s for s in self.recent if math.hypot(s[1] - x, s[2] - y) <= self.cluster_m]
            if len(group) < self.frames:
                continue
            newest = max(group)
            sx = sum(s[1] for s in group) / len(group)
            sy = sum(s[2] for s in group) / len(group)
            top = max(s[3] for s in group)
            if keep is not None and not keep(sx, sy, top):
                continue
            d = math.hypot(sx - robot[0], sy - robot[1]) if robot is not None else 0.0
            util = top * math.exp(-d / distance_scale_m)
            if best is None or util > best[0]:
                best = (util, Sighting(sx, sy, top, newest[0], len(group)))
        return None if best is None else best[1]
