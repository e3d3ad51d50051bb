"""The last check before a velocity command leaves the local planner.

A trajectory that clears every obstacle is not yet a path that does: the robot lags behind its
reference after a scan (the base still turns while it ramps down), the tracker cuts the inside of
a curve, the pose estimate jumps at a loop closure. Session 9 read one such wall contact from a
recording (held-out indoor seed 6, "find cushions"): the plan passed a door jamb at 0.50 m, the
robot, still turning from its scan, drove 0.35 m inside it and touched the jamb.

So each command is checked as what it would do if it were held: the arc of constant (v, w) from
the estimated pose for ``horizon_s`` (long enough to cover the stopping distance and a few
control periods). The arc's samples enter the same chance constraint as the plan's states; a
sample counts only when it is riskier than where the robot already is, so a robot next to a
door frame can still drive away from it (the depth guard's rule). A blocked command keeps its
turn and loses its forward speed: turning on the spot sweeps nothing for a round robot.
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from .collision import GaussianIndex
from .primitives import integrate


@dataclass(frozen=True)
class CommandGuardConfig:
    horizon_s: float = 0.8        # the command held this long (0.5 m/s: 0.4 m ahead)
    step_s: float = 0.1           # spacing of the arc's samples in time

    def __post_init__(self) -> None:
        if not (self.horizon_s > 0 and 0 < self.step_s <= self.horizon_s):
            raise ValueError(f"need horizon_s > 0 and 0 < step_s <= horizon_s, got {self.horizon_s}, {self.step_s}")


def command_arc(pose: np.ndarray, v: float, w: float, cfg: CommandGuardConfig,
                horizon_s: float | None = None) -> np.ndarray:
    """States (N×3) the robot passes holding (v, w) from ``pose`` (x, y, theta) for the horizon
    (``cfg.horizon_s``, or less where given)."""
    h = cfg.horizon_s if horizon_s is None else min(cfg.horizon_s, horizon_s)
    t = np.arange(1, max(1, int(np.ceil(h / cfg.step_s - 1e-9))) + 1) * cfg.step_s
    return integrate(np.asarray(pose, np.float64), v, w, np.minimum(t, max(h, 0.0)))


def command_blocked(indexes: Iterable[GaussianIndex | None], pose: np.ndarray, v: float, w: float,
                    cfg: CommandGuardConfig, horizon_s: float | None = None) -> bool:
    """True when holding (v, w) takes the robot somewhere riskier than here, and over the
    chance constraint, for any of these obstacle indexes (the map's, the newest depth frames').
    ``horizon_s`` shortens the arc: a trajectory that ends sooner stops the robot there (its
    end was checked by the plan), and the arc must not run on past it into what the robot is
    approaching."""
    if abs(v) < 1e-9 or (horizon_s is not None and horizon_s <= 0):
        return False
    arc = command_arc(pose, v, w, cfg, horizon_s)[:, :2]
    here_xy = np.asarray(pose, np.float64)[None, :2]
    for index in indexes:
        if index is None or index.n == 0:
            continue
        here = float(index.risk(here_xy)[0])
        risk = index.risk(arc)
        if bool(np.any((risk > index.model.delta) & (risk > here + 1e-12))):
            return True
    return False
