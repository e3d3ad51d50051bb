"""Odometry as a visual-inertial estimator reports it: a drifting estimate, corrected by loop
closures when the robot comes back to a place it has seen.

Drift. The estimate integrates the true velocities through a wrong speed scale (drawn once), a
yaw-rate bias (drawn once) and white noise, applied only while the base moves (a VIO standing
still barely drifts). Defaults, and where they come from:

- ``v_scale_std = 0.01``: translation drift about 1 % of the distance travelled — the figure the
  benchmark issue asks for, and the order VIO benchmarks report for good estimators (EuRoC-style
  evaluations such as Delmerico & Scaramuzza, ICRA 2018: roughly 0.5–2 % of the distance); the
  paper's robot uses the ZED 2i's own VIO;
- ``w_bias_std = 1e-4`` rad/s (≈ 0.35°/min, 20°/h while moving): yaw is unobservable in VIO
  and drifts with the residual gyro bias; a few degrees over several minutes, the order those
  evaluations show;
- ``v_noise = 0.01`` m/s/√Hz and ``w_noise = 0.001`` rad/s/√Hz: the random-walk part (over
  100 m at 0.5 m/s, about 0.1 m and 0.8° 1-σ).
  ``tests/sim/test_sim_sensing.py`` measures the result: 0.4–2.5 % of 100 m on average.

Loop closures. Every ``place_spacing_m`` of travel the estimator keeps a place (time, true pose,
estimated pose). When the robot is back within ``loop_radius_m`` of a place, facing within
``loop_max_angle_deg`` of how it faced then, having travelled ``loop_min_travel_m`` since, a
place recognition succeeds with probability ``loop_closure_prob`` (checked once per place
spacing of travel, so it is not retried every step). The closure aligns the current estimate
with the old one: it brings the estimate's error back to what it was at that place (a VIO
cannot know the truth; it can only agree with its own earlier map). The correction ``delta``
(world frame, left-multiplied, ``delta · T_est = T_corrected``) is reported with the time of
that place, which is what :class:`operators.msgs.PoseCorrection` carries: everything
estimated since then moves. No closures at all with ``loop_closure_prob = 0``. Seeded, so runs
repeat exactly.

Relocalisation against a prior map. ``prior`` holds the places an earlier run in the same world
kept (its estimates are the frame its saved map is in). Coming within ``loop_radius_m`` of one,
facing the same way, is recognised like a revisit (same probability, one try per place spacing,
no travel needed) and brings the estimate to the error that run had there: from then on the
robot's estimate agrees with the loaded map instead of drifting away from it. Such a correction
moves what was estimated since the previous relocalisation (the estimate before it already
agreed with the map).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import takewhile

import numpy as np

from operators.common.geometry import wrap_angle

from .kinematics import unicycle_step


@dataclass(frozen=True)
class DriftParams:
    v_scale_std: float = 0.01        # fractional speed-scale error (drawn once)
    w_bias_std: float = 1e-4         # rad/s yaw-rate bias (drawn once)
    v_noise: float = 0.01            # m/s white-noise density (per sqrt(Hz))
    w_noise: float = 0.001           # rad/s white-noise density
    loop_closure_prob: float = 0.7   # a revisit is recognised with this probability (0: never)
    loop_radius_m: float = 1.5       # a revisit: this close to a kept place ...
    loop_max_angle_deg: float = 60.0  # ... facing about the same way (the camera sees the same)
    loop_min_travel_m: float = 10.0  # ... after travelling at least this far since
    place_spacing_m: float = 2.0     # a place is kept every this many metres of travel

    def check(self) -> None:
        if min(self.v_scale_std, self.w_bias_std, self.v_noise, self.w_noise) < 0:
            raise ValueError("drift: the standard deviations must be >= 0")
        if not 0.0 <= self.loop_closure_prob <= 1.0:
            raise ValueError(f"drift: loop_closure_prob must be in [0, 1], got {self.loop_closure_prob}")
        if self.loop_radius_m <= 0 or self.place_spacing_m <= 0 or self.loop_min_travel_m < 0:
            raise ValueError("drift: loop_radius_m and place_spacing_m must be > 0, loop_min_travel_m >= 0")


@dataclass(frozen=True)
class Correction:
    since_ns: int
    stamp_ns: int
    dx: float
    dy: float
    dtheta: float                    # delta = rotation by dtheta, then translation (dx, dy)


@dataclass(frozen=True)
class Place:
    stamp_ns: int
    travelled_m: float
    true: tuple[float, float, float]
    est: tuple[float, float, float]


def _compose(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float, float]:
    """a · b for planar poses (x, y, theta)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], wrap_angle(a[2] + b[2])


def _inverse(a: tuple[float, float, float]) -> tuple[float, float, float]:
    c, s = math.cos(a[2]), math.sin(a[2])
    return -(c * a[0] + s * a[1]), s * a[0] - c * a[1], wrap_angle(-a[2])


class DriftingOdometry:
    def __init__(self, x: float, y: float, theta: float, params: DriftParams, seed: int) -> None:
        params.check()
        self.p = params
        self.rng = np.random.default_rng([int(seed), 7919])
        self.scale = 1.0 + float(self.rng.normal(0.0, params.v_scale_std))
        self.bias = float(self.rng.normal(0.0, params.w_bias_std))
        self.x, self.y, self.theta = float(x), float(y), float(theta)
        self.travelled_m = 0.0
        self.places: list[Place] = [Place(0, 0.0, (self.x, self.y, self.theta), (self.x, self.y, self.theta))]
        self._next_place_m = params.place_spacing_m
        self._next_check_m = 0.0
        self.closures = 0
        self.prior: list[Place] = []     # places of an earlier run: relocalise into its frame
        self.relocalisations = 0
        self._relocalised_ns = 0

    def step(self, v: float, w: float, dt: float) -> None:
        if abs(v) < 1e-6 and abs(w) < 1e-6:
            return
        sq = math.sqrt(1.0 / dt)
        vm = v * self.scale + float(self.rng.normal(0.0, self.p.v_noise)) * sq * min(1.0, abs(v))
        wm = w + self.bias + float(self.rng.normal(0.0, self.p.w_noise)) * sq
        self.x, self.y, self.theta = unicycle_step(self.x, self.y, self.theta, vm, wm, dt)
        self.travelled_m += abs(v) * dt

    def error(self, x: float, y: float, theta: float) -> tuple[float, float, float]:
        """The estimate's error as a world-frame transform E with T_est = E · T_true."""
        return _compose((self.x, self.y, self.theta), _inverse((x, y, theta)))

    def maybe_close(self, now_ns: int, x: float, y: float, theta: float) -> Correction | None:
        """Keep places as the robot travels; on a recognised revisit, return the correction applied.

        ``x, y, theta`` is the true pose: the simulator stands in for place recognition (does the
        camera see a place it saw before?); only the correction leaves this class."""
        p = self.p
        if self.travelled_m >= self._next_place_m:
            self.places.append(Place(now_ns, self.travelled_m, (x, y, theta), (self.x, self.y, self.theta)))
            self._next_place_m = self.travelled_m + p.place_spacing_m
        if p.loop_closure_prob <= 0 or self.travelled_m < self._next_check_m:
            return None
        here = (x, y, theta)
        own = self._nearest(takewhile(lambda pl: self.travelled_m - pl.travelled_m >= p.loop_min_travel_m, self.places),
                            here)                          # places are in travel order
        prior = self._nearest(self.prior, here)
        if own is None and prior is None:
            return None
        self._next_check_m = self.travelled_m + p.place_spacing_m   # one try per place spacing
        if self.rng.random() >= p.loop_closure_prob:
            return None
        if prior is not None and (own is None or prior[0] <= own[0]):
            pl, since = prior[1], self._relocalised_ns
            self._relocalised_ns = now_ns
            self.relocalisations += 1
        else:
            pl, since = own[1], own[1].stamp_ns      # type: ignore[index]
            self.closures += 1
        e_old = _compose(pl.est, _inverse(pl.true))                 # the error it had at that place
        target = _compose(e_old, here)                             # where the estimate should be now
        delta = _compose(target, _inverse((self.x, self.y, self.theta)))
        self.x, self.y, self.theta = target
        return Correction(since, now_ns, delta[0], delta[1], delta[2])

    def _nearest(self, places, here: tuple[float, float, float]) -> tuple[float, Place] | None:
        """The place nearest ``here`` (true poses) within the loop radius, facing about the same way."""
        p, best = self.p, None
        for pl in places:
            d = math.hypot(here[0] - pl.true[0], here[1] - pl.true[1])
            if d <= p.loop_radius_m and abs(wrap_angle(here[2] - pl.true[2])) <= math.radians(p.loop_max_angle_deg):
                if best is None or d < best[0]:
                    best = (d, pl)
        return best
