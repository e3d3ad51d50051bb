"""Motion primitives of a unicycle: constant (v, w) held for dt, integrated in closed form.

    dx/dt = v cos(theta),  dy/dt = v sin(theta),  dtheta/dt = w

A primitive's shape does not depend on where it starts (the dynamics are invariant under SE(2)),
so the sample offsets are computed once in the robot frame and moved to each state by a rotation
and a translation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_W_EPS = 1e-9


def integrate(state: np.ndarray, v: np.ndarray | float, w: np.ndarray | float,
              t: np.ndarray | float) -> np.ndarray:
    """Exact unicycle state after holding (v, w) for time t from ``state`` (…×3); broadcasts."""
    s = np.asarray(state, np.float64)
    x, y, th = s[..., 0], s[..., 1], s[..., 2]
    v = np.asarray(v, np.float64)
    w = np.asarray(w, np.float64)
    t = np.asarray(t, np.float64)
    th1 = th + w * t
    turning = np.abs(w) > _W_EPS
    w_safe = np.where(turning, w, 1.0)
    # straight-line limit of the arc formula, chosen elementwise to avoid 0/0
    dx = np.where(turning, v / w_safe * (np.sin(th1) - np.sin(th)), v * t * np.cos(th))
    dy = np.where(turning, -v / w_safe * (np.cos(th1) - np.cos(th)), v * t * np.sin(th))
    return np.stack(np.broadcast_arrays(x + dx, y + dy, th1), axis=-1)


@dataclass(frozen=True)
class PrimitiveSet:
    """The (v, w) grid, its costs and the robot-frame sample offsets of each primitive."""

    controls: np.ndarray     # K×2 (v, w)
    dt: float
    cost: np.ndarray         # K   lam*dt + (v^2 + w^2)*dt
    offsets: np.ndarray      # K×S×3 robot-frame states at the S sample times (last = end state)
    sample_t: np.ndarray     # S   times of the samples within the primitive (0 < t <= dt)

    @classmethod
    def grid(cls, v_max: float, w_max: float, n_v: int, n_w: int, dt: float, lam: float,
             v_min: float = 0.0, sample_spacing: float = 0.1) -> "PrimitiveSet":
        """Controls on an n_v × n_w grid spanning [v_min, v_max] × [-w_max, w_max], without (0, 0)."""
        if not (v_max > 0 and w_max > 0 and dt > 0):
            raise ValueError("v_max, w_max and dt must be > 0")
        if n_v < 2 or n_w < 2:
            raise ValueError("need at least 2 speeds and 2 yaw rates to span the limits")
        if not v_min <= v_max or lam < 0:
            raise ValueError("need v_min <= v_max and lam >= 0")
        vs = np.linspace(v_min, v_max, n_v)
        ws = np.linspace(-w_max, w_max, n_w)
        vv, ww = np.meshgrid(vs, ws, indexing="ij")
        ctrl = np.stack([vv.ravel(), ww.ravel()], axis=1)
        ctrl = ctrl[~((np.abs(ctrl[:, 0]) < 1e-12) & (np.abs(ctrl[:, 1]) < 1e-12))]
        reach = max(abs(v_min), v_max) * dt
        n_s = max(2, int(math.ceil(reach / sample_spacing)) + 1)
        ts = np.linspace(dt / n_s, dt, n_s)
        offs = integrate(np.zeros(3), ctrl[:, None, 0], ctrl[:, None, 1], ts[None, :])
        cost = lam * dt + (ctrl[:, 0] ** 2 + ctrl[:, 1] ** 2) * dt
        return cls(controls=ctrl, dt=dt, cost=cost, offsets=offs, sample_t=ts)

    def apply(self, state: np.ndarray) -> np.ndarray:
        """World-frame samples (K×S×3) of every primitive started at ``state`` (x, y, theta)."""
        x, y, th = float(state[0]), float(state[1]), float(state[2])
        c, s = math.cos(th), math.sin(th)
        o = self.offsets
        out = np.empty_like(o)
        out[..., 0] = x + c * o[..., 0] - s * o[..., 1]
        out[..., 1] = y + s * o[..., 0] + c * o[..., 1]
        out[..., 2] = th + o[..., 2]
        return out

    @property
    def v_max(self) -> float:
        return float(np.max(np.abs(self.controls[:, 0])))
