"""Link loss between the robot and the gpu machine: the router between them drops everything
for 10 s during a run (no carrier change at either end, as on a radio fade).

The robot side must keep running and its driver must stop the base within 1 s of the last
fresh command; nothing may crash or restart; each side's recorder records what it saw; when
the link returns the gpu side's outputs must resume by themselves. Measured numbers are
printed (pytest -s) and written to ``linkloss.json`` in the test's tmp dir.
"""
from __future__ import annotations

import json
import os
import time


from tests.network import twohost as th
from tests.network.netns import TwoHosts, stop_process
from tests.network.ops import read_tap

CUT_S = 10.0


def _first(rows: list[dict], pred) -> dict | None:
    return next((r for r in rows if pred(r)), None)


def _max_gap(times: list[int]) -> float:
    return max(((b - a) / 1e9 for a, b in zip(times, times[1:])), default=float("inf"))


def _recorded(path: str) -> dict[str, list[int]]:
    """topic -> receive times (ns) in a recording, also one still being written."""
    from atlas_flow.mcapio import McapReader

    out: dict[str, list[int]] = {}
    try:
        for m in McapReader(path).records():
            out.setdefault(m.channel.topic, []).append(m.log_time)
    except (OSError, ValueError):   # not there yet, or its first records not yet written
        pass
    return out


def run_cut(net: TwoHosts, out: str, zenoh: dict | None, resume_within_s: float) -> dict:
    """Start both machines, cut the link for CUT_S once the base moves, restore it, wait for
    the commands to come back; returns the measurements (and the raw rows under ``_``)."""
    graph = th.write_graph(os.path.join(out, "g.yaml"), th.graph_dict(net.robot.ip, net.gpu.ip, out, zenoh=zenoh))
    robot, gpu = th.start_pair(net, graph, out)
    rtap, gtap = os.path.join(out, "robot_tap.jsonl"), os.path.join(out, "gpu_tap.jsonl")
    logs = lambda: th.read_log(os.path.join(out, "robot.log"))[-3000:] + th.read_log(os.path.join(out, "gpu.log"))[-3000:]  # noqa: E731

    assert th.wait_for(lambda: sum(r["input"] == "cmd_vel" and r["v"] > 0 for r in read_tap(rtap)) >= 25, 25), logs()
    recs = [os.path.join(out, f"rec-{m}.mcap") for m in ("robot", "gpu")] if th.recorder_available() else []
    assert th.wait_for(lambda: all(_recorded(r) for r in recs), 15), "the recorders recorded nothing"
    pids_before = {h.ns: set(h.pids()) for h in net.hosts}
    t_cut = time.time_ns()
    net.cut("far")
    time.sleep(CUT_S)
    pids_during = {h.ns: set(h.pids()) for h in net.hosts}
    t_restore = time.time_ns()
    net.restore()

    def resumed() -> bool:
        rows = read_tap(rtap)
        return any(r["input"] == "cmd" and r["rx"] > t_restore for r in rows) and \
            any(r["input"] == "cmd_vel" and r["rx"] > t_restore and r["v"] > 0 for r in rows)
    th.wait_for(resumed, resume_within_s + 5)
    time.sleep(1.0)
    pids_after = {h.ns: set(h.pids()) for h in net.hosts}
    alive = robot.poll() is None and gpu.poll() is None
    codes = (stop_process(robot), stop_process(gpu))
    launcher_logs = th.read_log(os.path.join(out, "robot.log")) + th.read_log(os.path.join(out, "gpu.log"))

    rows, grows = read_tap(rtap), read_tap(gtap)
    cmds = [r for r in rows if r["input"] == "cmd"]
    vel = [r for r in rows if r["input"] == "cmd_vel"]
    last_fresh = max(r["rx"] for r in cmds if r["rx"] < t_restore)
    stop = _first(vel, lambda r: r["rx"] > last_fresh and r["v"] == 0 and r["w"] == 0)
    cmd_back = _first(cmds, lambda r: r["rx"] > t_restore)
    odom_back = _first(grows, lambda r: r["rx"] > t_restore)
    moving_again = _first(vel, lambda r: r["rx"] > t_restore and r["v"] > 0)
    window = lambda r: r["rx"] >= t_cut  # noqa: E731  (to the end: a stall may end after the restore)
    local_vel = [r["rx"] for r in vel if window(r)]
    local_odom = [r["rx"] for r in rows if r["input"] == "odom" and window(r)]
    m = {
        "cut_s": CUT_S, "zenoh": zenoh or "defaults",
        "last_fresh_cmd_after_cut_s": (last_fresh - t_cut) / 1e9,
        "stop_latency_s": stop and (stop["rx"] - last_fresh) / 1e9,
        "gpu_cmd_resumed_after_s": cmd_back and (cmd_back["rx"] - t_restore) / 1e9,
        "robot_odom_at_gpu_resumed_after_s": odom_back and (odom_back["rx"] - t_restore) / 1e9,
        "base_moving_again_after_s": moving_again and (moving_again["rx"] - t_restore) / 1e9,
        "robot_local_max_gap_s": max(_max_gap(local_vel), _max_gap(local_odom)),
        "driver_outputs_during_cut": sum(1 for r in vel if stop and stop["rx"] <= r["rx"] < t_restore),
        "late_samples_after_restore": sum(1 for r in cmds + grows if r["rx"] > t_restore and r["rx"] - r["stamp"] > 1e9),
    }
    with open(os.path.join(out, "linkloss.json"), "w") as f:
        json.dump(m, f, indent=1)
    print("\nlink loss:", json.dumps(m))
    m["_"] = dict(alive=alive, codes=codes, pids=(pids_before, pids_during, pids_after), logs=launcher_logs,
                  vel=vel, grows=grows, stop=stop, t_cut=t_cut, t_restore=t_restore,
                  moving_again=moving_again, cmd_back=cmd_back, odom_back=odom_back)
    return m


def test_link_cut_for_10s(two_hosts, tmp_path):
    """With the recommended robot-link settings (a lease longer than the outage)."""
    m = run_cut(two_hosts, str(tmp_path), th.ROBOT_LINK, resume_within_s=8.0)
    raw = m.pop("_")
    # nothing crashed or restarted: same processes before, during and after, clean stop
    assert raw["alive"] and raw["codes"] == (0, 0), raw["logs"][-3000:]
    before, during, after = raw["pids"]
    assert before == during == after
    assert "exited with" not in raw["logs"]
    # the robot side kept running on its own: local data never paused
    assert m["robot_local_max_gap_s"] < 1.0, m
    # the driver stopped the base within 1 s of the last fresh command, and kept it stopped
    assert raw["stop"] is not None and m["stop_latency_s"] <= 1.0, m
    during_cut = [r for r in raw["vel"] if raw["stop"]["rx"] <= r["rx"] < raw["t_restore"]]
    assert len(during_cut) >= 0.5 * 50 * (CUT_S - 1), m          # still ticking at 50 Hz
    assert all(r["v"] == 0 and r["w"] == 0 for r in during_cut), "the base moved while the link was down"
    # each side recorded what it saw: the gpu side nothing from the robot during the cut
    assert not [r for r in raw["grows"] if raw["t_cut"] + 1e9 < r["rx"] < raw["t_restore"]]
    # the gpu side's outputs resumed without restarting anything, and the base moves again
    assert raw["cmd_back"] is not None and m["gpu_cmd_resumed_after_s"] <= 8.0, m
    assert raw["odom_back"] is not None and m["robot_odom_at_gpu_resumed_after_s"] <= 8.0, m
    assert raw["moving_again"] is not None, m
    if th.recorder_available():  # the graph's own recorder on each machine, when the CLI has it
        t_cut, t_restore = raw["t_cut"], raw["t_restore"]
        robot = _recorded(os.path.join(str(tmp_path), "rec-robot.mcap"))
        gpu = _recorded(os.path.join(str(tmp_path), "rec-gpu.mcap"))
        odom = "atlas/twohost/sensor/odom"
        # the robot's recorder saw its own odometry throughout; the gpu's saw a hole, then more
        assert _max_gap([t for t in robot[odom] if t >= t_cut]) < 1.0
        assert any(t < t_cut for t in robot[odom]) and any(t > t_restore for t in robot[odom])
        assert _max_gap(gpu[odom]) > 0.5 * CUT_S
        assert any(t < t_cut for t in gpu[odom]) and any(t > t_restore for t in gpu[odom])


def test_outage_longer_than_lease_keeps_robot_local_traffic(two_hosts, tmp_path):
    zen = dict(th.ROBOT_LINK, **{"transport/link/tx/lease": 3000})
    m = run_cut(two_hosts, str(tmp_path), zen, resume_within_s=8.0)
    m.pop("_")
    assert m["stop_latency_s"] is not None and m["stop_latency_s"] <= 1.0, m
    assert m["robot_local_max_gap_s"] < 1.0, m
