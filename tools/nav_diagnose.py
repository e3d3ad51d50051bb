"""Where a navigation mission's time went, read from its recording.  SCORING SIDE: it reads the
world's ground truth (where the task's targets are, the building's exit), which the robot never sees.

    .venv/bin/python tools/nav_diagnose.py runs/eval_paper-*/atlas-indoor-1-s6 [RUN_DIR ...]
    .venv/bin/python tools/nav_diagnose.py --targets runs/eval_paper-*/atlas-indoor-1-s6

Per run directory (as ``tools/eval_paper.py`` and ``atlas-flow mission`` leave them: ``summary.json``,
``logs/sim.log`` — the world the sim really ran — and ``mission.mcap`` with the light topics):

- ``time``: sim seconds by the global planner's plan status (``global_planner/reference_path``):
  scan, explore, reached (dwells), and relevance targets split by whether the target lay within
  ``--near`` metres of a true target (``ok-true``) or not (``ok-false``);
- ``switches``: how often the relevance target moved by more than 1.2 m from one plan to the next;
- ``arrivals``: per ``reached`` dwell, the nearest true target's distance and bearing from the
  robot's heading, the judge's best score during the dwell with the sim label of its best match
  (the label is in the judge's description for evaluation only), and how far the robot stood from
  the planner's target (both in the estimated frame) — with ``on`` when that target lay within
  0.5 m of a true one;
- ``the judge said yes``: when, during which plan, the sim label of its best match and how far
  the robot stood from the nearest true target (the scored distance);
- ``sightings``: frames whose verdict carried a match hot beyond the judge's range, how many of them
  lay within 0.5 m of a true target, and the places the planner went closer to (plan kind
  ``sighting``) with their distance from a true target (estimated points shifted by the odometry's
  error at the time);
- indoor worlds: ``entered`` — sim s at which the robot first stood in the building's corridor
  (the start is in the grounds; a late entry is a lap round the building) and ``at door`` —
  seconds just outside the exit (3 m), and of those not driving (|v| < 0.05 m/s).

``--targets`` also lists each relevance target held longer than 3 s."""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from atlas_flow.mcapio import McapReader  # noqa: E402
from atlas_flow.messages import decode, resolve_type  # noqa: E402
from operators.common.geometry import wrap_angle  # noqa: E402
from operators.judge.operator import Judge  # noqa: E402
from operators.sim.core import SimConfig  # noqa: E402
from operators.sim.groundtruth import (_closest_points, sim_world_from_log, target_shapes,  # noqa: E402
                                       targets_for, world_for)

TOPICS = ("global_planner/reference_path", "sim/odom", "judge/verdict", "global_planner/local_goal")


@dataclass
class Diagnosis:
    run: str
    success: bool
    sp_pl: float
    time: dict[str, float] = field(default_factory=dict)
    switches: int = 0
    # per arrival: nearest true target's distance and bearing (°), the judge's best and its label, the
    # planner's target: its distance from the robot and from the nearest true target
    arrivals: list[tuple[float, float, float, str, float, float]] = field(default_factory=list)
    held: list[tuple[float, float, float, float, float]] = field(default_factory=list)  # t, x, y, seconds, true dist
    indoor: bool = False                      # a world with a building (entered_s, door_s apply)
    entered_s: float | None = None
    door_s: float = 0.0
    door_still_s: float = 0.0
    # the judge's "yes": sim s, the plan status then, the label of its best match, the robot's distance
    # from the nearest true target; None when it never said yes
    final_yes: tuple[float, str, str, float] | None = None
    sightings: int = 0                        # verdicts with a match hot beyond the judge's range
    sightings_on: int = 0                     # ... of them within 0.5 m of a true target
    first_on: float | None = None             # ... the first such, sim s
    sighted: list[tuple[float, float]] = field(default_factory=list)   # sighting targets: sim s, true distance


def _topic(full: str) -> str:
    return "/".join(full.rsplit("/", 2)[-2:])


def diagnose(run_dir: Path, near_m: float = 1.5) -> Diagnosis:
    summary = json.loads((run_dir / "summary.json").read_text())
    log = run_dir / "logs" / "sim.log"
    world_p = sim_world_from_log(log.read_text()) if log.is_file() else None
    if world_p is None:
        raise ValueError(f"{log}: no 'sim world' line, so the world is unknown")
    kind = world_p["kind"]
    world = world_for(kind, world_p["seed"], scale=world_p["scale"])
    shapes = target_shapes(world, targets_for(summary["task"]))
    d = Diagnosis(run_dir.name, bool(summary["success"]), float(summary["sp_pl"]))
    paths: list[tuple[float, str, np.ndarray]] = []
    poses: list[tuple[float, float, float, float, float]] = []      # t, x, y, theta, v (true)
    arrival: list | None = None
    status = None
    pose = est = None
    target: np.ndarray | None = None          # the last relevance target planned (estimated frame)
    sighted_xy = np.zeros(2)                  # the last sighting target (true frame)
    for m in McapReader(run_dir / "mission.mcap").records():
        tp = _topic(m.topic)
        if tp not in TOPICS:
            continue
        msg = decode(resolve_type(m.channel.type_name), m.data)
        t = msg.header.stamp / 1e9
        if tp == "sim/odom":
            th = msg.true_theta if msg.true_theta is not None else msg.theta
            x = msg.true_x if msg.true_x is not None else msg.x
            y = msg.true_y if msg.true_y is not None else msg.y
            pose = (t, x, y, th, msg.v)
            est = (msg.x, msg.y)
            poses.append(pose)
        elif tp == "global_planner/reference_path":
            paths.append((t, msg.status, msg.points.array()[-1, :2].astype(float)))
            if msg.status == "ok":
                target = paths[-1][2]
            if msg.kind == "sighting" and msg.status == "ok" and est is not None and pose is not None:
                xy = paths[-1][2] + np.array([pose[1] - est[0], pose[2] - est[1]])
                if not d.sighted or np.linalg.norm(xy - sighted_xy) > 1.2:
                    d.sighted.append((t - (poses[0][0] if poses else t), _dist(shapes, xy)))
                sighted_xy = xy
        elif tp == "global_planner/local_goal":
            if msg.status == "reached" and status != "reached" and pose is not None:
                c = _closest_points(shapes, np.array([pose[1:3]]))[0]
                bearing = math.degrees(float(wrap_angle(math.atan2(c[1] - pose[2], c[0] - pose[1]) - pose[3])))
                arrival = [math.hypot(c[0] - pose[1], c[1] - pose[2]), bearing, 0.0, "", math.nan, math.nan]
                if target is not None and est is not None:
                    arrival[4] = math.hypot(target[0] - est[0], target[1] - est[1])
                    arrival[5] = _dist(shapes, target)
                d.arrivals.append(arrival)               # filled in by the verdicts that follow
            elif msg.status != "reached":
                arrival = None
            status = msg.status
        elif tp == "judge/verdict":
            label = msg.description.split("[sim label there: ")[1].split("]")[0] \
                if "[sim label there: " in msg.description else ""
            if arrival is not None and msg.score > arrival[2]:
                arrival[2], arrival[3] = float(msg.score), label
            if msg.sighting is not None and est is not None and pose is not None:
                d.sightings += 1
                on = _dist(shapes, np.array(msg.sighting[:2]) + [pose[1] - est[0], pose[2] - est[1]]) <= 0.5
                d.sightings_on += on
                if on and d.first_on is None:
                    d.first_on = t - (poses[0][0] if poses else t)
            if msg.done and d.final_yes is None and pose is not None:
                dist = _dist(shapes, pose[1:3])
                d.final_yes = (t - (poses[0][0] if poses else t), status or "", label, dist)
    _plan_time(d, paths, shapes, near_m)
    if kind == "indoor" and "building_m" in world.info:
        d.indoor = True
        _door(d, poses, world.info)
    d.arrivals = [tuple(a) for a in d.arrivals]
    return d


def _dist(shapes, xy) -> float:
    """Distance from a point to the nearest true target (inf: the task names none in this world)."""
    return float(shapes.distances(np.asarray(xy, float)[None]).min()) if len(shapes) else math.inf


def _plan_time(d: Diagnosis, paths, shapes, near_m: float) -> None:
    """Each plan holds until the next one; consecutive relevance plans within 1.2 m are one target."""
    segs: list[list] = []
    for i, (t, st, xy) in enumerate(paths):
        dt = (paths[i + 1][0] if i + 1 < len(paths) else t) - t
        if segs and segs[-1][1] == st and np.linalg.norm(segs[-1][2] - xy) < 1.2:
            segs[-1][3] += dt
            continue
        if st == "ok" and any(s[1] == "ok" for s in segs[-1:]):
            d.switches += 1
        segs.append([t, st, xy, dt])
    t0 = paths[0][0] if paths else 0.0
    for t, st, xy, dt in segs:
        key = st
        if st == "ok":
            dist = _dist(shapes, xy)
            key = "ok-true" if dist <= near_m else "ok-false"
            if dt > 3.0:
                d.held.append((t - t0, float(xy[0]), float(xy[1]), dt, dist))
        d.time[key] = d.time.get(key, 0.0) + dt


def _door(d: Diagnosis, poses, info: dict) -> None:
    """The building spans x 0..L, y 0..H; its corridor runs along y = H/2, the exit at x = L."""
    L, H = info["building_m"]
    half = info["corridor_w"] / 2
    yc = H / 2
    t0 = poses[0][0] if poses else 0.0
    for (ta, x, y, _th, v), (tb, *_) in zip(poses[:-1], poses[1:]):
        if L <= x <= L + 3.0 and abs(y - yc) < 2.5:
            d.door_s += tb - ta
            if abs(v) < 0.05:
                d.door_still_s += tb - ta
        if d.entered_s is None and 0.0 < x < L - 0.5 and abs(y - yc) < half:
            d.entered_s = ta - t0


def describe(d: Diagnosis, targets: bool = False) -> str:
    tm = " ".join(f"{k} {v:.0f}" for k, v in sorted(d.time.items()))
    arr = " ".join(f"[{a[0]:.1f} m {a[1]:+.0f}° judge {a[2]:.2f} {a[3]}; target {a[4]:.1f} m{' on' if a[5] < 0.5 else ''}]"
                   for a in d.arrivals)
    out = [f"{d.run}: {'found' if d.success else 'FAILED'}, SP/PL {d.sp_pl:.2f}; time (sim s): {tm}; "
           f"target switches {d.switches}"]
    if d.indoor or d.door_s or d.entered_s is not None:
        ent = "never" if d.entered_s is None else f"{d.entered_s:.0f} s"
        out.append(f"  entered the building: {ent}; at the exit door {d.door_s:.0f} s "
                   f"({d.door_still_s:.0f} s not driving)")
    if d.final_yes is not None:
        t, st, label, dist = d.final_yes
        out.append(f"  the judge said yes at {t:.0f} s (plan {st or '-'}), its best match {label or '?'}, "
                   f"the robot {dist:.2f} m from the nearest true target")
    if d.sightings:
        went = " ".join(f"[{t:.0f} s, {dist:.1f} m]" for t, dist in d.sighted) or "none"
        first = "" if d.first_on is None else f" (the first at {d.first_on:.0f} s)"
        out.append(f"  sightings beyond the judge's range: {d.sightings} frames, {d.sightings_on} within 0.5 m of a "
                   f"true target{first}; went closer (sim s, distance from a true target): {went}")
    out.append(f"  arrivals (nearest true target, its bearing, the judge's best; the planner's target): {arr or 'none'}")
    if targets:
        for t, x, y, dt, dist in d.held:
            out.append(f"    {t:6.1f} s  target ({x:.1f}, {y:.1f}) held {dt:.1f} s, {dist:.1f} m from a true target")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", type=Path, help="mission run directories")
    ap.add_argument("--near", type=float, default=1.5, help="a relevance target this close to a true one is 'true'")
    ap.add_argument("--targets", action="store_true", help="list the relevance targets held > 3 s")
    ap.add_argument("--json", type=Path, help="also write the diagnoses here")
    a = ap.parse_args(argv)
    found = [r for r in a.runs if all((r / f).is_file() for f in ("summary.json", "mission.mcap", "logs/sim.log"))]
    for r in a.runs:
        if r not in found:
            print(f"{r}: not a mission run directory (summary.json, mission.mcap, logs/sim.log); skipped",
                  file=sys.stderr)
    if not found:
        return 2
    diags = [diagnose(r, a.near) for r in found]
    for dg in diags:
        print(describe(dg, a.targets))
    on = [x for dg in diags for x in dg.arrivals if x[5] < 0.5]
    judge_m, ahead = Judge.Params().max_depth, SimConfig().camera_forward    # the defaults, not a run's --set
    if len(diags) > 1 and on:
        true_d = np.array([x[0] for x in on])
        print(f"all runs: {len(on)} arrivals at a target within 0.5 m of a true one; the robot stood "
              f"{np.median(true_d):.2f} m from the true target (median; {true_d.min():.2f}-{true_d.max():.2f}), "
              f"{np.mean(true_d <= judge_m + ahead):.0%} of them within {judge_m + ahead:.2f} m (the judge's "
              f"{judge_m:.1f} m range from a camera {ahead:.2f} m ahead)")
    if a.json:
        a.json.write_text(json.dumps([dg.__dict__ for dg in diags], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
