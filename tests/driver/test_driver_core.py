"""Driver logic: limits, acceleration ramps, the watchdog, the e-stop, adapters."""
from __future__ import annotations

import math

import pytest

from operators.driver.core import DiffDriveAdapter, DriverCore, Limits

MS = 1_000_000


def test_speed_limits_clamp():
    d = DriverCore(Limits(max_v=0.8, max_reverse_v=0.3, max_w=1.0, max_acc=100.0, max_alpha=100.0))
    d.command(5.0, -3.0, 0)
    d.update(0)
    out = d.update(100 * MS)
    assert (out.v, out.w) == (0.8, -1.0)
    d.command(-2.0, 0.5, 150 * MS)
    out = d.update(200 * MS)
    assert (out.v, out.w) == (-0.3, 0.5)


def test_acceleration_ramps():
    d = DriverCore(Limits(max_acc=1.0, max_alpha=2.0))
    d.command(0.8, 1.0, 0)
    d.update(0)
    vs = []
    for k in range(1, 11):
        d.command(0.8, 1.0, k * 50 * MS)
        out = d.update(k * 50 * MS)
        vs.append((out.v, out.w))
    assert vs[0] == pytest.approx((0.05, 0.1))
    assert vs[3] == pytest.approx((0.2, 0.4))
    assert vs[-1] == pytest.approx((0.5, 1.0))     # w saturates at 0.5 s, v still ramping
    assert all(b[0] - a[0] <= 0.05 + 1e-12 for a, b in zip(vs, vs[1:]))


def test_watchdog_stops_a_base_whose_commander_went_quiet():
    d = DriverCore(Limits(timeout_s=0.5, max_acc=10.0, max_alpha=10.0))
    d.command(0.5, 0.2, 0)
    d.update(0)
    assert d.update(100 * MS).reason == "cmd"
    assert d.update(500 * MS).v == pytest.approx(0.5)     # exactly at the timeout: still fresh
    out = d.update(550 * MS)
    assert (out.v, out.w, out.reason) == (0.0, 0.0, "watchdog")
    assert d.update(600 * MS).reason == "watchdog"
    assert d.watchdog_trips == 1
    d.command(0.5, 0.0, 700 * MS)                          # a fresh command resumes (with the ramp)
    out = d.update(750 * MS)
    assert out.reason == "cmd" and 0 < out.v <= 0.5


def test_no_command_yet_is_idle_not_a_trip():
    d = DriverCore()
    out = d.update(10 * MS)
    assert (out.v, out.w, out.reason) == (0.0, 0.0, "idle") and d.watchdog_trips == 0


def test_estop_zeroes_at_once_and_latches():
    d = DriverCore(Limits(max_acc=100.0, max_alpha=100.0))
    d.command(0.8, 0.0, 0)
    d.update(0)
    assert d.update(100 * MS).v == 0.8
    d.set_estop(True, "bumper")
    d.command(0.8, 0.0, 150 * MS)
    out = d.update(200 * MS)
    assert (out.v, out.reason) == (0.0, "estop")
    d.set_estop(False)
    d.command(0.8, 0.0, 250 * MS)
    assert d.update(300 * MS).reason == "cmd"


def test_nan_commands_are_ignored():
    d = DriverCore()
    d.command(math.nan, 0.0, 0)
    assert d.last_cmd_ns is None


def test_bad_limits():
    with pytest.raises(ValueError):
        DriverCore(Limits(max_v=0.0))
    with pytest.raises(ValueError):
        DriverCore(Limits(timeout_s=-1.0))


def test_diff_drive_adapter():
    got = []
    a = DiffDriveAdapter(lambda l, r: got.append((l, r)), track_m=0.5, wheel_radius_m=0.1)
    a.send(1.0, 0.0)
    a.send(0.0, 2.0)
    assert got[0] == pytest.approx((10.0, 10.0))
    assert got[1] == pytest.approx((-5.0, 5.0))
