"""tools/soak.py's verdict on sampled curves: flat memory, files and drops pass; a leak, a file
descriptor leak, new queue drops or a restart in the second half are named."""
from __future__ import annotations

import importlib.util
import sys

from mission_helpers import REPO


def _soak():
    spec = importlib.util.spec_from_file_location("soak", REPO / "tools" / "soak.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["soak"] = mod
    spec.loader.exec_module(mod)
    return mod


def samples(rss, fds=lambda t: 40, dropped=lambda t: 0, pid=lambda t: 1, minutes=60, every_s=60):
    out = []
    for i in range(int(minutes * 60 / every_s) + 1):
        t = i * every_s
        out.append({"t": t, "nodes": {"mapper": {"pid": pid(t), "rss_mb": rss(t), "fds": fds(t),
                                                 "dropped": dropped(t), "restarts": 0}}})
    return out


def test_slope_is_per_ten_minutes():
    soak = _soak()
    assert abs(soak.slope_per_10min([0, 60, 120, 180], [100, 101, 102, 103]) - 10.0) < 1e-9
    assert soak.slope_per_10min([0, 60], [1, 2]) == 0.0


def test_flat_curves_pass_and_warm_up_growth_is_ignored():
    soak = _soak()
    # grows for the first 20 minutes (the map fills), then flat with noise
    v = soak.verdict(samples(lambda t: min(t, 1200) / 10 + (t // 60 % 2)), rss_slope_mb=5.0)
    assert v["flat"] is True and v["why"] == "flat"
    assert v["nodes"]["mapper"]["rss_mb_per_10min"] < 1.0


def test_a_leak_a_file_leak_drops_and_a_restart_are_named():
    soak = _soak()
    v = soak.verdict(samples(lambda t: 300 + t / 60), rss_slope_mb=5.0)   # +10 MB per 10 min
    assert v["flat"] is False and "mapper: memory +10.0 MB/10 min" in v["why"]
    v = soak.verdict(samples(lambda t: 300, fds=lambda t: 40 + t // 600), rss_slope_mb=5.0)
    assert v["flat"] is False and "open files" in v["why"]
    v = soak.verdict(samples(lambda t: 300, dropped=lambda t: 50 * t // 60), rss_slope_mb=5.0)   # steady 50/min
    assert v["flat"] is True, v
    v = soak.verdict(samples(lambda t: 300, dropped=lambda t: max(0, t - 2700) * 2), rss_slope_mb=5.0)  # from 45 min
    assert v["flat"] is False and "queue drops rising" in v["why"]
    v = soak.verdict(samples(lambda t: 300, pid=lambda t: 1 if t < 3000 else 2), rss_slope_mb=5.0)
    assert v["flat"] is False and "restarted" in v["why"]
    assert soak.verdict(samples(lambda t: 1, minutes=1), 5.0)["flat"] is None   # too few samples
