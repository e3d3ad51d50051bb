"""Odometry as a VIO would report it: a drifting estimate with occasional loop closures.

The estimate integrates the true velocities through a wrong scale, a yaw-rate bias and white
noise, all applied only while the base moves (a VIO standing still barely drifts). Every
``loop_closure_s`` of sim time a loop closure is found with probability ``loop_closure_prob``:
the estimate snaps to the truth and the correction ``delta`` (world frame, left-multiplied,
``delta · T_est = T_true``) is reported with the time of the previous closure, which is what
:class:`operators.msgs.PoseCorrection` carries. Seeded, so runs repeat exactly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .geometry import wrap_angle
from .kinematics import unicycle_step


@dataclass(frozen=True)
class DriftParams:
    v_scale_std: float = 0.01        # fractional speed-scale error (drawn once)
    w_bias_std: float = 0.0015       # rad/s yaw-rate bias (drawn once)
    v_noise: float = 0.01            # m/s white-noise density (per sqrt(Hz))
    w_noise: float = 0.003           # rad/s white-noise density
    loop_closure_s: float = 30.0     # how often a closure may happen (0: never)
    loop_closure_prob: float = 0.7


@dataclass(frozen=True)
class Correction:
    since_ns: int
    stamp_ns: int
    dx: float
    dy: float
    dtheta: float                    # delta = rotation by dtheta, then translation (dx, dy)


class DriftingOdometry:
    def __init__(self, x: float, y: float, theta: float, params: DriftParams, seed: int) -> None:
        self.p = params
        self.rng = np.random.default_rng([int(seed), 7919])
        self.scale = 1.0 + float(self.rng.normal(0.0, params.v_scale_std))
        self.bias = float(self.rng.normal(0.0, params.w_bias_std))
        self.x, self.y, self.theta = float(x), float(y), float(theta)
        self.last_closure_ns = 0
        self.next_check_ns = int(params.loop_closure_s * 1e9) if params.loop_closure_s > 0 else None

    def step(self, v: float, w: float, dt: float) -> None:
        if abs(v) < 1e-6 and abs(w) < 1e-6:
            return
        sq = math.sqrt(1.0 / dt)
        vm = v * self.scale + float(self.rng.normal(0.0, self.p.v_noise)) * sq * min(1.0, abs(v))
        wm = w + self.bias + float(self.rng.normal(0.0, self.p.w_noise)) * sq
        self.x, self.y, self.theta = unicycle_step(self.x, self.y, self.theta, vm, wm, dt)

    def maybe_close(self, now_ns: int, x: float, y: float, theta: float) -> Correction | None:
        """At each closure time, maybe snap to the truth; returns the correction applied."""
        if self.next_check_ns is None or now_ns < self.next_check_ns:
            return None
        self.next_check_ns += int(self.p.loop_closure_s * 1e9)
        if self.rng.random() >= self.p.loop_closure_prob:
            return None
        dth = wrap_angle(theta - self.theta)
        c, s = math.cos(dth), math.sin(dth)
        dx = x - (c * self.x - s * self.y)
        dy = y - (s * self.x + c * self.y)
        corr = Correction(self.last_closure_ns, now_ns, dx, dy, dth)
        self.x, self.y, self.theta = float(x), float(y), float(theta)
        self.last_closure_ns = now_ns
        return corr
