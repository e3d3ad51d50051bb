"""The paper's seven robot experiments (Table "Overview of robot experiments") in our worlds.

    .venv/bin/python tools/eval_paper.py --dry-run                     # the plan: starts and SPs
    .venv/bin/python tools/eval_paper.py --quick --json docs/results/paper-quick.json
    .venv/bin/python tools/eval_paper.py --experiments indoor-1,outdoor-3 --seeds 6,7 --jobs 2
    .venv/bin/python tools/eval_paper.py --preset oracle --quick       # the upper bound
    .venv/bin/python tools/eval_paper.py --seeds 6,7,8,9,10 --json R.json --resume   # grow R.json sitting by sitting

Experiments (the paper's tasks, worlds at full size: the 180 × 120 m park is 21,600 m², the
paper's largest area 21,870 m²; the building ~49 × 20 m, the paper's 973 m²):

    indoor-1   "find cushions"
    indoor-2   "find plants", then re-tasked "exit the building"
    outdoor-1  "navigate to the entrance of the pier", on a prior map built by a first run
               (tele-operated along the ground-truth path, ``graphs/sim_pier_build.yaml``)
    outdoor-2  "inspect road blockage"
    outdoor-3  "find the parking lot"
    outdoor-4  "find river near road"
    outdoor-5  "find boardwalk near road"

Per seed, the start pose is drawn (seeded) among the free places whose ground-truth SP into
the task's target region lies in the experiment's range, chosen so SP falls near the paper's
ground truth (GT column): indoor >= 25 m, outdoor-1 about 185 m, outdoor-2/3 40-50 m. Our park is
too small for the paper's outdoor-4/5 (GT 473 m and 672 m): every river and boardwalk point
lies within ~110 m / ~125 m of any start, so those two take starts among the farthest the park
has (SP >= 80 m / >= 100 m) and say so. Our building's cushions and plants are never 25 m apart from
any place inside it (at most 10-15 m), so indoor starts lie in the grounds around it: the robot
has to find its way in. Each task's sim-time limit scales with its SP (``300 s + 8 s/m``).

Every experiment and seed runs ``atlas`` and the semantic-blind ``frontier`` baseline (same
worlds, sensing, judge and scoring; ``operators/mission/bench.py``), with honest sensing by
default (drifting odometry with loop closures, stereo-like depth, the graph's encoder) or
``--preset oracle`` (ground-truth poses, clean depth, sim labels). Scoring is ground truth and
only scoring: SP = shortest path from the start into the task's target region, success = the
judge said yes while the robot was inside that region; ``map_sp_m`` is the paper's SP (the
robot's final planning graph). Writes a table beside the paper's rows, a PNG per run (the
trajectory over the ground-truth floor plan), ``plots/experiments.png`` (per experiment our PL
and SP/PL beside the paper's; ``--plots-from RESULTS.json`` draws it again from a JSON without
running anything) and JSON (``--json``; also results.json in --out). The whole benchmark (70 missions and 5 map
builds) outlasts one sitting: ``--resume`` keeps the missions already in the JSON and runs the
rest, each row naming the commit it ran at (``commits`` lists them all).

Bad input (an unknown experiment id, a task whose targets are not in the world, a seed with no
start in range) is reported in one line naming it; the other experiments still run, and the
exit status is 2. Ctrl-C (or SIGTERM) stops the running missions within seconds, processes
included, starts no new one, writes the missions that ended before it and exits 130; a second
Ctrl-C kills at once.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import math
import subprocess
import sys
import threading
import time
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from atlas_flow.progress import Progress  # noqa: E402
from operators.mission.bench import METHODS, aggregate, run_graph, summary_row  # noqa: E402
from operators.mission.run import exit_code_after_signal, interrupted, stop_on_signals  # noqa: E402

ROBOT_RADIUS = 0.3
START_CLEARANCE_M = 0.5      # a start keeps this much room beyond the robot's radius
TIME_BASE_S, TIME_PER_M = 300.0, 8.0


@dataclass(frozen=True)
class PaperRow:
    pl: float
    sp: float | None          # on the robot's full planning graph (our map_sp_m)
    sp_pl: float | None
    gt: float                 # ground truth (our sp_m)
    gt_pl: float
    area_m2: float
    gaussians: float


@dataclass(frozen=True)
class Experiment:
    id: str
    tasks: tuple[str, ...]
    world: str
    graph: str
    sp_range: tuple[float, float]
    paper: PaperRow
    prior_map: bool = False
    prefer_start_in: tuple[str, ...] = ()
    note: str = ""


EXPERIMENTS: tuple[Experiment, ...] = (
    Experiment("indoor-1", ("find cushions",), "indoor", "graphs/sim_indoor.yaml", (25.0, 45.0),
               PaperRow(72.53, 34.87, 0.48, 29.72, 0.41, 973.28, 0.63e6), prefer_start_in=("building",),
               note="no indoor start is 25 m from a cushion: starts in the grounds"),
    Experiment("indoor-2", ("find plants", "exit the building"), "indoor", "graphs/sim_indoor_retask.yaml",
               (20.0, 40.0), PaperRow(44.55, 31.60, 0.71, 30.16, 0.68, 973.28, 0.45e6),
               prefer_start_in=("building",), note="SP range on the first task"),
    Experiment("outdoor-1", ("navigate to the entrance of the pier",), "outdoor", "graphs/sim_pier.yaml",
               (170.0, 200.0), PaperRow(185.78, None, None, 184.86, 0.99, 3346.50, 2.66e6), prior_map=True),
    Experiment("outdoor-2", ("inspect road blockage",), "outdoor", "graphs/sim_outdoor.yaml", (40.0, 50.0),
               PaperRow(94.25, 45.16, 0.48, 43.52, 0.46, 1063.57, 1.09e6)),
    Experiment("outdoor-3", ("find the parking lot",), "outdoor", "graphs/sim_outdoor.yaml", (40.0, 50.0),
               PaperRow(69.19, 46.44, 0.67, 43.22, 0.62, 1280.10, 1.47e6)),
    Experiment("outdoor-4", ("find river near road",), "outdoor", "graphs/sim_outdoor.yaml", (80.0, 700.0),
               PaperRow(742.42, 473.64, 0.64, 472.55, 0.64, 17791.14, 7.77e6),
               note="the park allows ~110 m at most (paper 473 m)"),
    Experiment("outdoor-5", ("find boardwalk near road",), "outdoor", "graphs/sim_outdoor.yaml", (100.0, 700.0),
               PaperRow(1257.53, 688.90, 0.55, 671.76, 0.53, 21870.34, 11.28e6),
               note="the park allows ~125 m at most (paper 672 m)"),
)
BY_ID = {e.id: e for e in EXPERIMENTS}
QUICK = ("indoor-1", "outdoor-3")
BUILD_GRAPH = "graphs/sim_pier_build.yaml"
PLACES_FILE = "places.json"      # beside the build run's map: its odometry's places (the sim's, to relocalise)


class PlanError(Exception):
    """A (experiment, seed) that cannot be run: the message names it."""


@dataclass
class Plan:
    exp: Experiment
    seed: int
    start: tuple[float, float, float]
    sp_m: float
    start_in: str
    timeout_s: float
    sp_path: list = field(default_factory=list)

    @property
    def task(self) -> str:
        return " -> ".join(self.exp.tasks)


# ---------------------------------------------------------------- planning (ground truth)

def _world(kind: str, seed: int):
    from operators.sim.groundtruth import world_for

    return world_for(kind, seed, 1.0)


def where(world, xy) -> str:
    """The smallest named region of the world containing ``xy`` (for the report)."""
    best = ("", math.inf)
    for name, rects in world.regions.items():
        for x0, y0, x1, y1 in rects:
            if x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1 and (x1 - x0) * (y1 - y0) < best[1]:
                best = (name, (x1 - x0) * (y1 - y0))
    return best[0] or world.kind


def choose_start(exp: Experiment, seed: int, world=None) -> Plan:
    """A start pose (seeded) whose ground-truth SP into the first task's region is in range."""
    import numpy as np

    from operators.sim import groundtruth as gt

    world = world or _world(exp.world, seed)
    try:
        region = gt.target_region(world, exp.tasks[0], ROBOT_RADIUS)
        for t in exp.tasks[1:]:
            gt.target_region(world, t, ROBOT_RADIUS)
    except (KeyError, ValueError) as e:
        raise PlanError(f"{exp.id} seed {seed}: {e.args[0] if e.args else e}") from None
    lo, hi = exp.sp_range
    field_m = gt.distance_field(world, region)
    spec = world.grid
    # the grid field is never shorter than the taut SP and at most ~8 % longer
    rr, cc = np.nonzero((field_m >= lo) & (field_m <= hi * 1.09))
    xs = spec.origin[0] + (cc + 0.5) * spec.resolution
    ys = spec.origin[1] + (rr + 0.5) * spec.resolution
    rng = np.random.default_rng([int(seed), zlib.crc32(exp.id.encode())])
    order = rng.permutation(len(xs))
    preferred = [k for k in order if where(world, (xs[k], ys[k])) in exp.prefer_start_in] if exp.prefer_start_in else []
    tried = 0
    for k in preferred + [k for k in order if k not in set(preferred)]:
        if tried >= 60:
            break
        x, y = float(xs[k]), float(ys[k])
        if not world.free(x, y, ROBOT_RADIUS + START_CLEARANCE_M):
            continue
        tried += 1
        sp = gt.region_shortest_path(world, (x, y), region)
        if lo <= sp.length <= hi:
            theta = float(rng.uniform(-math.pi, math.pi))
            return Plan(exp, seed, (round(x, 3), round(y, 3), round(theta, 4)), float(sp.length), where(world, (x, y)),
                        time_limit(sp.length), sp.points.round(3).tolist())
    finite = field_m[np.isfinite(field_m)]
    far = float(finite.max()) if finite.size else 0.0
    raise PlanError(f"{exp.id} seed {seed}: no start with SP in [{lo:.0f}, {hi:.0f}] m for {exp.tasks[0]!r} "
                    f"(the farthest free place is ~{far:.0f} m away)")


def time_limit(sp_m: float) -> float:
    """Sim seconds a task may take: scales with its SP (the robot drives at most 0.5 m/s)."""
    return round(TIME_BASE_S + TIME_PER_M * sp_m)


def make_plan(ids: list[str], seeds: list[int]) -> tuple[list[Plan], list[str]]:
    plans, errors = [], []
    for i in ids:
        exp = BY_ID.get(i)
        if exp is None:
            errors.append(f"unknown experiment {i!r} (experiments: {', '.join(BY_ID)})")
            continue
        for seed in seeds:
            try:
                plans.append(choose_start(exp, seed))
            except PlanError as e:
                errors.append(str(e))
    return plans, errors


# ---------------------------------------------------------------- running

def sets_for(exp: Experiment, sets: list[str]) -> list[str]:
    """``--set`` overrides for one experiment: plain ones, and ``ID:``- or ``WORLD:``-prefixed ones of it."""
    out = []
    for item in sets:
        head, sep, rest = item.partition(":")
        if sep and "=" not in head and (head in BY_ID or head in ("indoor", "outdoor")):
            if head in (exp.id, exp.world):
                out.append(rest)
        else:
            out.append(item)
    return out


def mission_sets(plan: Plan, method: str, preset: list[str], extra: list[str]) -> list[str]:
    from operators.mission.graphs import world_overrides

    x, y, th = plan.start
    return (world_overrides(plan.exp.world, plan.seed, 1.0) + [f"sim.start=[{x}, {y}, {th}]",
            f"mission.tasks={json.dumps(list(plan.exp.tasks))}", f"mission.timeout_s={plan.timeout_s}"]
            + METHODS[method] + preset + sets_for(plan.exp, extra))


def wall_limit(plan: Plan, factor: float) -> float:
    """Wall seconds for a mission: the sim runs at half speed or slower on a loaded machine."""
    return factor * len(plan.exp.tasks) * plan.timeout_s / 0.5 + 600.0


_build_locks: dict[tuple[str, int], threading.Lock] = {}
_builds: dict[tuple[str, int], str] = {}


def prior_map(plan: Plan, out: Path, preset: list[str], extra: list[str], factor: float, verbose: bool) -> str:
    """Run 1 of outdoor-1: tele-operate from the start to the target and save the map (once per seed)."""
    from operators.mission.graphs import world_overrides

    key = (plan.exp.id, plan.seed)
    lock = _build_locks.setdefault(key, threading.Lock())
    with lock:
        if key in _builds:
            return _builds[key]
        run_dir = out / f"build-{plan.exp.id}-s{plan.seed}"
        map_dir = run_dir / "map"
        if (map_dir / "index.json").exists():       # built by an earlier sitting in this --out (--resume)
            print(f"[eval_paper] {plan.exp.id} seed {plan.seed}: the prior map {map_dir} is there already", flush=True)
            _builds[key] = str(map_dir)
            return _builds[key]
        x, y, th = plan.start
        sets = (world_overrides(plan.exp.world, plan.seed, 1.0, nodes=("teleop", "sim"))
                + [f"sim.start=[{x}, {y}, {th}]", f"teleop.target={plan.exp.tasks[0]}",
                   f"mapper.save_map_on_exit={map_dir}", f"sim.save_places={run_dir / PLACES_FILE}"]
                + [s for s in preset if not s.startswith("judge.")]
                + [s for s in sets_for(plan.exp, extra) if s.split(".")[0] in ("sim", "mapper", "encoder", "teleop")])
        print(f"[eval_paper] {plan.exp.id} seed {plan.seed}: building the prior map ...", flush=True)
        res, wall = run_graph(ROOT / BUILD_GRAPH, sets, run_dir, wall_limit(plan, factor), verbose=verbose)
        if not (map_dir.exists() and any(map_dir.iterdir())):
            raise RuntimeError(f"{plan.exp.id} seed {plan.seed}: the prior-map run left no map in {map_dir} "
                               f"(exit {res.code}; logs in {run_dir}/logs)")
        print(f"[eval_paper]   prior map built in {wall:.0f} s wall: {map_dir}", flush=True)
        _builds[key] = str(map_dir)
        return _builds[key]


def mapped_area_m2(world, trajectory, reach_m: float = 5.0) -> float:
    """Area (m²) within the camera's range of the path: the part of the world the run sensed."""
    import numpy as np
    from scipy import ndimage

    spec = world.grid
    seen = np.zeros(spec.shape, bool)
    for x, y in trajectory:
        r, c = spec.cell_of(x, y)
        if spec.inside(r, c):
            seen[r, c] = True
    if not seen.any():
        return 0.0
    d = ndimage.distance_transform_edt(~seen) * spec.resolution
    return float((d <= reach_m).sum() * spec.resolution ** 2)


def run_one(plan: Plan, method: str, out: Path, preset: list[str], preset_name: str, extra: list[str],
            factor: float, verbose: bool) -> dict:
    exp = plan.exp
    run_dir = out / f"{method}-{exp.id}-s{plan.seed}"
    sets = mission_sets(plan, method, preset, extra)
    row = {"id": exp.id, "task": plan.task, "world": exp.world, "seed": plan.seed, "method": method,
           "prior_map": exp.prior_map, "sensing": preset_name, "start": list(plan.start), "start_in": plan.start_in,
           "timeout_s": plan.timeout_s}
    try:
        if exp.prior_map:
            map_dir = Path(prior_map(plan, out, preset, extra, factor, verbose))
            sets.append(f"mapper.load_map={map_dir}")
            places = map_dir.parent / PLACES_FILE
            if places.is_file():
                sets.append(f"sim.prior_places={places}")
            else:          # a map built before the places were saved: the mission drifts from it
                print(f"[eval_paper]   {places} is missing: no relocalisation against the map", flush=True)
        res, wall = run_graph(ROOT / exp.graph, sets, run_dir, wall_limit(plan, factor), verbose=verbose)
        r = summary_row(res, wall)
    except Exception as e:   # a run that could not start is a failed run, reported, not a crash
        r = {"success": False, "sp": plan.sp_m, "pl": math.nan, "sp_pl": 0.0, "map_sp": math.nan, "collisions": 0,
             "sim_s": math.nan, "gaussians": 0, "segments": [], "wall_s": 0.0, "run_dir": str(run_dir),
             "reason": f"did not run: {e}"}
    traj = [p for s in r.get("segments", []) for p in s.get("trajectory", [])]
    world = _world(exp.world, plan.seed)
    row.update(success=r["success"], pl_m=r["pl"], sp_m=r["sp"] if math.isfinite(r["sp"]) else plan.sp_m,
               sp_pl=r["sp_pl"], map_sp_m=r["map_sp"], collisions=r["collisions"], gaussians=r.get("gaussians", 0),
               area_m2=round(mapped_area_m2(world, traj), 1), wall_s=r["wall_s"], sim_s=r["sim_s"],
               reason=r["reason"], run_dir=r["run_dir"],
               segments=[{k: v for k, v in s.items() if k != "trajectory"} for s in r.get("segments", [])])
    try:
        row["plot"] = plot_run(world, plan, method, traj, row, out / "plots")
    except Exception as e:       # a plot is a nicety; the numbers are the result
        row["plot"] = f"(no plot: {e})"
    return row


# ---------------------------------------------------------------- output

def plot_run(world, plan: Plan, method: str, traj: list, row: dict, out_dir: Path) -> str:
    """PNG: the trajectory (truth) over the ground-truth floor plan, the target region and SP."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from operators.sim import groundtruth as gt

    out_dir.mkdir(parents=True, exist_ok=True)
    spec = world.grid
    h, w = spec.shape
    ext = (spec.origin[0], spec.origin[0] + w * spec.resolution, spec.origin[1], spec.origin[1] + h * spec.resolution)
    fig, ax = plt.subplots(figsize=(10, 10 * h / w + 0.8), dpi=110)
    ax.imshow(world.occupancy, origin="lower", extent=ext, cmap="Greys", vmin=0, vmax=1.6, interpolation="nearest")
    colours = ("#2ca02c", "#1f77b4")
    for i, task in enumerate(plan.exp.tasks):
        region = gt.target_region(world, task, ROBOT_RADIUS)
        overlay = np.zeros((h, w, 4))
        overlay[region.success_mask] = matplotlib.colors.to_rgba(colours[i % 2], 0.45)
        ax.imshow(overlay, origin="lower", extent=ext, interpolation="nearest")
    sp = np.asarray(plan.sp_path)
    if len(sp):
        ax.plot(sp[:, 0], sp[:, 1], "--", color="#ff7f0e", lw=1.5, label=f"ground-truth SP {plan.sp_m:.1f} m")
    t = np.asarray(traj)
    if len(t):
        ax.plot(t[:, 0], t[:, 1], "-", color="#d62728", lw=1.8, label=f"{method} path {row['pl_m']:.1f} m")
        ax.plot(t[-1, 0], t[-1, 1], "s", color="#d62728", ms=7)
    ax.plot(plan.start[0], plan.start[1], "o", color="k", ms=7, label="start")
    ax.set_title(f"{plan.exp.id} seed {plan.seed} {method}: '{plan.task}' — "
                 f"{'success' if row['success'] else 'failed'}, SP/PL {row['sp_pl']:.2f}", fontsize=10)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    path = out_dir / f"{plan.exp.id}-s{plan.seed}-{method}.png"
    fig.savefig(path)
    plt.close(fig)
    return str(path)


def plot_bars(result: dict, out_dir: Path) -> str:
    """PNG: per experiment, our path lengths and SP/PL beside the paper's (means over seeds;
    a failed run counts SP/PL 0, as in the table). Drawn from results JSON alone."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    rows = result.get("experiments") or []
    ids = [i for i in dict.fromkeys(r["id"] for r in rows)]
    if not ids:
        raise ValueError("no experiments in the results")
    methods = [m for m in dict.fromkeys(r["method"] for r in rows)]
    paper = result.get("paper") or {}
    colours = {"paper": "#7f7f7f", "atlas": "#d62728", "frontier": "#1f77b4"}
    fig, (ax_pl, ax_r) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=110)
    groups = ["paper"] + methods
    w = 0.8 / len(groups)
    x = np.arange(len(ids))
    for j, g in enumerate(groups):
        xs = x + (j - (len(groups) - 1) / 2) * w
        if g == "paper":
            pl = [paper.get(i, {}).get("pl", np.nan) for i in ids]
            sp = [paper.get(i, {}).get("gt", np.nan) for i in ids]
            ratio = [paper.get(i, {}).get("gt_pl", np.nan) for i in ids]
            ok = ["" for _ in ids]
        else:
            mine = [[r for r in rows if r["id"] == i and r["method"] == g] for i in ids]
            pl = [np.mean([r["pl_m"] for r in m]) if m else np.nan for m in mine]
            sp = [np.mean([r["sp_m"] for r in m]) if m else np.nan for m in mine]
            ratio = [np.mean([r["sp_pl"] for r in m]) if m else np.nan for m in mine]
            ok = [f"{sum(bool(r['success']) for r in m)}/{len(m)}" if m else "" for m in mine]
        label = "paper (real robot)" if g == "paper" else g
        ax_pl.bar(xs, pl, w, color=colours.get(g, None), label=f"{label}: PL")
        ax_pl.plot(xs, sp, "_", color="k", ms=14, mew=2, label="SP (ground truth)" if j == 0 else None)
        bars = ax_r.bar(xs, ratio, w, color=colours.get(g, None), label=label)
        for b, t in zip(bars, ok):
            if t:
                ax_r.annotate(f"{t} ok", (b.get_x() + b.get_width() / 2, b.get_height()), ha="center", va="bottom",
                              fontsize=7, xytext=(0, 2), textcoords="offset points")
    for ax in (ax_pl, ax_r):
        ax.set_xticks(x, ids)
    ax_pl.set_ylabel("path length (m)")
    ax_pl.set_title("path length PL (bars); shortest path SP (black ticks)", fontsize=10)
    ax_pl.legend(fontsize=7)
    ax_r.set_ylabel("SP/PL (failed run = 0)")
    ax_r.set_ylim(0, 1.05)
    ax_r.set_title("efficiency SP/PL; successes per method", fontsize=10)
    ax_r.legend(fontsize=7)
    commits = ", ".join(result.get("commits") or [result.get("commit", "?")])   # resumed runs: every commit
    fig.suptitle(f"eval_paper vs the paper: {result.get('sensing', '?')} sensing, seeds "
                 f"{','.join(str(s) for s in result.get('seeds', []))}, commit {commits} "
                 f"({result.get('date', '')[:10]})", fontsize=10)
    fig.tight_layout()
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "experiments.png"
    fig.savefig(path)
    plt.close(fig)
    return str(path)


def _f(v, fmt: str, width: int) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-".rjust(width)
    return format(v, fmt).rjust(width)


def table(rows: list[dict], ids: list[str]) -> str:
    head = (f"{'experiment':10} {'run':15} {'ok':>3} {'PL m':>7} {'SP m':>7} {'SP/PL':>5} {'map SP m':>8} "
            f"{'area m2':>8} {'Gaussians':>9} {'coll':>4} {'sim s':>6} {'wall s':>6}  note")
    lines = [head, "-" * len(head)]
    for i in ids:
        exp = BY_ID.get(i)
        if exp is None:
            continue
        p = exp.paper
        lines.append(f"{exp.id:10} {'paper (real)':15} {'yes':>3} {_f(p.pl, '.1f', 7)} {_f(p.gt, '.1f', 7)} "
                     f"{_f(p.gt_pl, '.2f', 5)} {_f(p.sp, '.1f', 8)} {_f(p.area_m2, '.0f', 8)} "
                     f"{_f(p.gaussians / 1e6, '.2f', 8)}M {'':>4} {'':>6} {'':>6}  {exp.note}")
        for r in (r for r in rows if r["id"] == i):
            lines.append(f"{'':10} {r['method'] + ' s' + str(r['seed']):15} {'yes' if r['success'] else 'no':>3} "
                         f"{_f(r['pl_m'], '.1f', 7)} {_f(r['sp_m'], '.1f', 7)} {_f(r['sp_pl'], '.2f', 5)} "
                         f"{_f(r['map_sp_m'], '.1f', 8)} {_f(r['area_m2'], '.0f', 8)} "
                         f"{_f(r['gaussians'] / 1e6, '.2f', 8)}M {r['collisions']:4d} {_f(r['sim_s'], '.0f', 6)} "
                         f"{_f(r['wall_s'], '.0f', 6)}  {r['reason'][:70]}")
    lines.append("")
    lines.append("paper: PL, GT (as our SP m: ground truth), GT/PL (as our SP/PL), SP on the planning graph "
                 "(as our map SP m); area = the paper's operational area, ours the area within 5 m of the path")
    return "\n".join(lines)


def summarize(rows: list[dict], methods: list[str]) -> dict:
    out = {}
    for m in methods:
        a = aggregate([r for r in rows if r["method"] == m])
        out[m] = {k: a[k] for k in ("missions_total", "success_rate", "sp_pl", "sp_pl_successes", "collisions",
                                    "missions_with_collisions")}
    return out


def row_order(key: tuple[str, int, str]) -> tuple:
    """Results in the paper's order of experiments, then seed, then ATLAS before its baseline."""
    exp, seed, method = key
    order = list(BY_ID)
    return (order.index(exp) if exp in order else len(order), exp, seed, list(METHODS).index(method)
            if method in METHODS else len(METHODS), method)


def previous_results(path: Path) -> tuple[dict, dict[tuple[str, int, str], dict]]:
    """An earlier results JSON and its missions by (experiment, seed, method); nothing when it is not there yet."""
    if not path.exists():
        return {}, {}
    before = json.loads(path.read_text())
    return before, {(r["id"], int(r["seed"]), r["method"]): r for r in before["experiments"]}


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              timeout=10).stdout.strip()
    except Exception:
        return ""


# ---------------------------------------------------------------- main

def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--experiments", default=",".join(BY_ID), help="comma-separated ids (default: all seven)")
    ap.add_argument("--seeds", default="6", help="comma-separated world seeds (report seeds are 6-10)")
    ap.add_argument("--quick", action="store_true", help=f"{' and '.join(QUICK)}, one seed (the first of --seeds)")
    ap.add_argument("--methods", default="atlas,frontier")
    ap.add_argument("--set", "-s", action="append", default=[], metavar="[ID:|WORLD:]NODE.PARAM=VALUE",
                    help="extra override for every mission (both methods), or only for one experiment / world")
    ap.add_argument("--preset", default="honest", help="sensing: honest (the graphs as they are) or oracle "
                                                       "(ground-truth poses, clean depth, sim labels)")
    ap.add_argument("--jobs", "-j", type=int, default=1, help="missions at a time")
    ap.add_argument("--json", help="write the results here (also results.json in --out)")
    ap.add_argument("--resume", action="store_true",
                    help="keep the missions already in the results (--json, else --out's results.json) and run "
                         "only the others: a benchmark too long for one sitting grows run by run")
    ap.add_argument("--out", help="directory of the runs and plots (default runs/eval_paper-<stamp>)")
    ap.add_argument("--wall-factor", type=float, default=2.0,
                    help="wall-clock limit per mission = FACTOR × its sim-time limit at half speed + 600 s")
    ap.add_argument("--dry-run", action="store_true", help="print the plan (start SPs) and stop")
    ap.add_argument("--plots-from", metavar="JSON", help="only draw experiments.png (bars against the paper) from "
                    "a results JSON, into --out (default: a folder named like the JSON, beside it); runs nothing")
    ap.add_argument("--verbose", "-v", action="store_true")
    args = ap.parse_args(argv)
    if args.plots_from:
        try:
            result = json.loads(Path(args.plots_from).read_text())
            png = plot_bars(result, Path(args.out) if args.out else Path(args.plots_from).with_suffix(""))
        except (OSError, ValueError, KeyError, TypeError) as e:
            print(f"eval_paper: {args.plots_from}: cannot draw its results: {type(e).__name__}: {e}", file=sys.stderr)
            return 2
        print(f"wrote {png}")
        return 0

    from operators.common.headless import headless_offline
    from operators.mission.graphs import preset_overrides

    headless_offline()
    try:
        preset = preset_overrides(args.preset)
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError as e:
        print(f"eval_paper: {e}", file=sys.stderr)
        return 2
    methods = [m for m in args.methods.split(",") if m]
    bad = [m for m in methods if m not in METHODS]
    if bad or not seeds:
        print(f"eval_paper: {'unknown method(s) ' + ', '.join(bad) if bad else 'no seeds'} "
              f"(methods: {', '.join(METHODS)})", file=sys.stderr)
        return 2
    ids = list(QUICK) if args.quick else [i.strip() for i in args.experiments.split(",") if i.strip()]
    if args.quick:
        seeds = seeds[:1]

    plans, errors = make_plan(ids, seeds)
    for e in errors:
        print(f"eval_paper: {e}", file=sys.stderr, flush=True)
    for p in plans:
        print(f"{p.exp.id} seed {p.seed} '{p.task}' SP {p.sp_m:.1f} m", flush=True)
    if args.dry_run or not plans:
        return 2 if errors else 0

    out = Path(args.out or ROOT / "runs" / f"eval_paper-{time.strftime('%Y%m%d-%H%M%S')}")
    out.mkdir(parents=True, exist_ok=True)
    command = "tools/eval_paper.py " + " ".join(argv if argv is not None else sys.argv[1:])
    done: dict[tuple[str, int, str], dict] = {}
    before: dict = {}
    if args.resume:
        try:
            before, done = previous_results(Path(args.json) if args.json else out / "results.json")
        except (OSError, ValueError, KeyError, TypeError) as e:
            print(f"eval_paper: --resume: {e}", file=sys.stderr)
            return 2
        if before.get("sensing", args.preset) != args.preset:
            print(f"eval_paper: --resume: those results are {before['sensing']} sensing, not {args.preset}",
                  file=sys.stderr)
            return 2
        print(f"[eval_paper] resuming: {len(done)} mission(s) kept", flush=True)
    meta = {"date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "commit": _commit(),
            "commands": before.get("commands", [before["command"]] if "command" in before else []) + [command],
            "sensing": args.preset, "sets": args.set, "errors": errors}
    jobs = [(p, m) for p in plans for m in methods if (p.exp.id, p.seed, m) not in done]
    lock = threading.Lock()

    def write() -> dict:
        rows = [done[k] for k in sorted(done, key=row_order)]
        every = list(dict.fromkeys(methods + [r["method"] for r in rows]))
        ran = list(dict.fromkeys(r["id"] for r in rows))
        result = {**meta, "commits": sorted({r.get("commit", "") for r in rows} - {""}),
                  "seeds": sorted({r["seed"] for r in rows} | set(seeds)),
                  "paper": {e.id: {"task": " -> ".join(e.tasks), **asdict(e.paper)} for e in EXPERIMENTS
                            if e.id in ran or e.id in ids},
                  "notes": {e.id: e.note for e in EXPERIMENTS if (e.id in ran or e.id in ids) and e.note},
                  "experiments": rows, "summary": summarize(rows, every)}
        for path in filter(None, [out / "results.json", args.json]):
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            Path(path).write_text(json.dumps(result, indent=2, default=float))
        return result

    def one(job) -> None:
        p, m = job
        if interrupted():
            return
        print(f"[eval_paper] {m}: {p.exp.id} seed {p.seed} '{p.task}' from {p.start} (SP {p.sp_m:.1f} m, "
              f"limit {p.timeout_s:.0f} sim s) ...", flush=True)
        r = run_one(p, m, out, preset, args.preset, args.set, args.wall_factor, args.verbose)
        if interrupted():   # stopped from outside: not a result
            print(f"[eval_paper]   {m} {p.exp.id} seed {p.seed}: interrupted, not counted", flush=True)
            return
        print(f"[eval_paper]   {m} {p.exp.id} seed {p.seed}: {'success' if r['success'] else 'FAILED'}: "
              f"PL {r['pl_m']:.1f} m, SP {r['sp_m']:.1f} m, SP/PL {r['sp_pl']:.2f}, {r['collisions']} collisions, "
              f"{r['wall_s']:.0f} s wall ({r['reason']})", flush=True)
        r["commit"] = meta["commit"]
        with lock:
            done[(p.exp.id, p.seed, m)] = r
            write()
            bar.update(note=f"last: {m} {p.exp.id} s{p.seed} {'success' if r['success'] else 'failed'}")

    bar = Progress(len(jobs), "eval_paper", unit="missions", every_s=300.0)
    ticking = threading.Event()

    def tick() -> None:      # missions take minutes to hours: keep the elapsed time moving
        while not ticking.wait(1.0):
            with lock:
                bar.set(bar.done)

    threading.Thread(target=tick, daemon=True).start()
    try:
        with stop_on_signals("eval_paper"), cf.ThreadPoolExecutor(max(1, args.jobs)) as pool:
            for f in [pool.submit(one, j) for j in jobs]:
                f.result()
    finally:
        ticking.set()
        bar.close()
    result = write()
    if interrupted():
        print(f"\n[eval_paper] interrupted: {len(done)} mission(s) ended before it; results so far in "
              f"{out / 'results.json'}", flush=True)
        return exit_code_after_signal(130)
    try:
        print(f"bars against the paper: {plot_bars(result, out / 'plots')}")
    except (ValueError, KeyError) as e:
        print(f"eval_paper: no experiments.png: {e}", file=sys.stderr)
    print("\n" + table(result["experiments"], list(result["paper"])))
    print()
    for m, s in result["summary"].items():
        print(f"{m:9} runs {s['missions_total']:3d}  success {s['success_rate']:.0%}  SP/PL {s['sp_pl']:.2f} "
              f"(failures count 0)  collisions {s['collisions']}")
    for e in errors:
        print(f"eval_paper: {e}", file=sys.stderr)
    print(f"\nruns, plots and results.json in {out}")
    return 2 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
