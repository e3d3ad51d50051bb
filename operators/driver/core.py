"""The driver's logic, free of transport: limits, watchdog, e-stop, and output adapters.

``DriverCore.update(now)`` is called on a fixed tick. It moves the output towards the latest
command within the speed limits and the acceleration limits, and commands a stop when the
latest command is older than ``timeout_s`` (a planner that died must not leave the base
driving) or while the e-stop is engaged. The e-stop zeroes the output at once, without the
acceleration ramp, and latches until it is released.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Protocol

import msgspec


class Limits(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The base's limits and the watchdog, defined once: the driver operator's Params extend
    this struct (``operators.driver.operator``), so these are also a graph's ``params:`` names."""

    max_v: float = 0.8          # m/s, forward
    max_reverse_v: float = 0.3  # m/s, backward
    max_w: float = 1.0          # rad/s
    max_acc: float = 1.0        # m/s²
    max_alpha: float = 2.0      # rad/s²
    timeout_s: float = 0.5

    def check(self) -> None:
        for name in ("max_v", "max_w", "max_acc", "max_alpha", "timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.max_reverse_v < 0:
            raise ValueError(f"max_reverse_v must be >= 0, got {self.max_reverse_v}")


@dataclass(frozen=True)
class Output:
    v: float
    w: float
    reason: str                 # "cmd" | "watchdog" | "estop" | "idle"


def _toward(cur: float, target: float, step: float) -> float:
    if target > cur + step:
        return cur + step
    if target < cur - step:
        return cur - step
    return target


class DriverCore:
    def __init__(self, limits: Limits | None = None) -> None:
        self.limits = limits or Limits()
        self.limits.check()
        self.target = (0.0, 0.0)
        self.last_cmd_ns: int | None = None
        self.last_update_ns: int | None = None
        self.estopped = False
        self.estop_reason = ""
        self.v = 0.0
        self.w = 0.0
        self.watchdog_trips = 0
        self._watchdog_active = False

    def command(self, v: float, w: float, now_ns: int) -> None:
        if not (math.isfinite(v) and math.isfinite(w)):
            return  # a NaN from a planner is no command at all; the watchdog will stop the base
        lim = self.limits
        self.target = (min(max(v, -lim.max_reverse_v), lim.max_v), min(max(w, -lim.max_w), lim.max_w))
        self.last_cmd_ns = now_ns

    def set_estop(self, engaged: bool, reason: str = "") -> None:
        self.estopped = bool(engaged)
        self.estop_reason = reason if engaged else ""
        if engaged:
            self.v = self.w = 0.0

    def update(self, now_ns: int) -> Output:
        lim = self.limits
        dt = 0.0 if self.last_update_ns is None else max(0.0, (now_ns - self.last_update_ns) * 1e-9)
        self.last_update_ns = now_ns
        if self.estopped:
            self.v = self.w = 0.0
            return Output(0.0, 0.0, "estop")
        stale = self.last_cmd_ns is None or (now_ns - self.last_cmd_ns) * 1e-9 > lim.timeout_s
        if stale:
            if self.last_cmd_ns is not None and not self._watchdog_active:
                self.watchdog_trips += 1
            self._watchdog_active = self.last_cmd_ns is not None
            # a stop, not a ramp: the commander is gone and nothing vouches for the path ahead
            self.v = self.w = 0.0
            return Output(0.0, 0.0, "watchdog" if self.last_cmd_ns is not None else "idle")
        self._watchdog_active = False
        tv, tw = self.target
        self.v = _toward(self.v, tv, lim.max_acc * dt)
        self.w = _toward(self.w, tw, lim.max_alpha * dt)
        return Output(self.v, self.w, "cmd")


class BaseAdapter(Protocol):
    """Where the driver's output goes: the sim (a ``cmd_vel`` topic) or a real base."""

    def send(self, v: float, w: float) -> None: ...


class TwistAdapter:
    """Publishes the command as a Twist through a callback (the sim and ROS-style bases)."""

    def __init__(self, publish: Callable[[float, float], None]) -> None:
        self.publish = publish

    def send(self, v: float, w: float) -> None:
        self.publish(v, w)


class DiffDriveAdapter:
    """Turns (v, ω) into left/right wheel speeds (rad/s) for a differential-drive base."""

    def __init__(self, write: Callable[[float, float], None], track_m: float, wheel_radius_m: float) -> None:
        if track_m <= 0 or wheel_radius_m <= 0:
            raise ValueError("track and wheel radius must be > 0")
        self.write, self.track, self.r = write, track_m, wheel_radius_m

    def send(self, v: float, w: float) -> None:
        left = (v - w * self.track / 2) / self.r
        right = (v + w * self.track / 2) / self.r
        self.write(left, right)
