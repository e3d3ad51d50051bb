"""Run simulated ATLAS missions over seeds × tasks × variants and print a table.

    .venv/bin/python tools/tune_nav.py --seeds 0,1 --tasks "find cushions;find plants"
    .venv/bin/python tools/tune_nav.py --seeds 0 --variant base= \
        --variant fast="local_planner.v_max=0.8;global_planner.dwell_s=1"
    .venv/bin/python tools/tune_nav.py --seeds 2 --scale 1.0 --tasks "find a bed" --json runs/tune/x.json

Each mission runs `atlas-flow mission` on a private copy of the graph (its own graph name, zenoh
port and recording path, so two missions in parallel never talk to each other), with the world's
seed and scale set on the `mission` and `sim` nodes and the variant's `--set` overrides. Per run
it reads `summary.json` and, from `mission.mcap`, where the path length went: the path travelled
before the global planner first had a relevance target (`PL@rel`, the exploring part), the time of
that first relevance plan, and how many plans were frontier / relevance / reached.  `SPL*` is
SP/PL as the summary computes it except that a success without moving (PL = 0: the target seen
and confirmed during the first scan) counts 1, not 0.

Missions take ~1-2 min of wall time each on two idle cores; `--jobs 2` is the most a shared
machine should get.

    .venv/bin/python tools/tune_nav.py --explain runs/tune/x/base-s0-0.4-find_the_tv --window 175,240

replays a run's recorded planner inputs (odometry, coverage, local relevance, region graph — record
them with `--record mapper/coverage --record clusterer/local_relevance`) into a fresh
`GlobalPlanner` of this checkout and prints each change of its decision (kind, status, target, the
plan's note, deferred targets): why the robot went where it went, and what a code change would do
in the same situation.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import math
import os
import shlex
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field

import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from atlas_flow.graph_network import free_port  # noqa: E402

DEFAULT_TASKS = "find cushions;find plants;find a bed;find the tv;find the refrigerator"
PYTHONPATH = ""          # --tree: run the missions on another copy of the code (a baseline)


@dataclass
class Job:
    variant: str
    seed: int
    scale: float
    task: str
    sets: list[str]
    run_dir: str
    record: list[str] = field(default_factory=list)


@dataclass
class Row:
    variant: str
    seed: int
    scale: float
    task: str
    success: bool = False
    sp: float = math.nan
    pl: float = math.nan
    sp_pl: float = 0.0                 # as the mission summary has it
    spl: float = 0.0                   # the same, but 1 for a success without moving (summary gives 0)
    collisions: int = -1
    sim_s: float = math.nan
    wall_s: float = math.nan
    reason: str = ""
    pl_at_rel: float = math.nan        # path travelled before the first relevance plan
    t_at_rel: float = math.nan         # sim seconds of the first relevance plan (from task start)
    plans: dict = field(default_factory=dict)
    run_dir: str = ""


def _private_graph(src: str, job: Job) -> str:
    with open(src) as f:
        g = yaml.safe_load(f)
    tag = os.path.basename(job.run_dir)
    g["name"] = f"tune-{tag}"[:60]
    net = g.setdefault("network", {})
    net["listen"] = [f"tcp/127.0.0.1:{free_port()}"]
    if g.get("record"):
        g["record"]["path"] = os.path.join(os.path.abspath(job.run_dir), "mission.mcap")
        g["record"]["topics"] = list(g["record"].get("topics", [])) + list(job.record)
    for n in g["nodes"]:
        if n["id"] in ("mission", "sim"):
            n.setdefault("params", {})
            n["params"]["seed"] = job.seed
            n["params"]["scale"] = job.scale
    os.makedirs(job.run_dir, exist_ok=True)
    out = os.path.join(job.run_dir, "graph.yaml")
    with open(out, "w") as f:
        yaml.safe_dump(g, f, sort_keys=False)
    return out


def analyse(mcap_path: str) -> tuple[float, float, dict]:
    """(path length before the first relevance plan, its sim time from the task start, plan counts)."""
    from atlas_flow.mcapio import McapReader
    from atlas_flow.messages import decode, resolve_type

    pl, last, t0 = 0.0, None, None
    pl_rel = t_rel = math.nan
    counts: dict[str, int] = {}
    types: dict[str, type] = {}
    for m in McapReader(mcap_path).messages():
        topic = m.topic.split("/", 2)[-1]
        if topic not in ("sim/odom", "global_planner/reference_path"):
            continue
        cls = types.get(m.channel.type_name) or types.setdefault(m.channel.type_name, resolve_type(m.channel.type_name))
        msg = decode(cls, m.data)
        ts = msg.header.stamp / 1e9
        if topic == "sim/odom":
            x = msg.true_x if msg.true_x is not None else msg.x
            y = msg.true_y if msg.true_y is not None else msg.y
            if last is not None:
                pl += math.hypot(x - last[0], y - last[1])
            last = (x, y)
            if t0 is None:
                t0 = ts
            continue
        counts[msg.status] = counts.get(msg.status, 0) + 1
        if msg.status == "ok" and math.isnan(pl_rel):
            pl_rel, t_rel = pl, ts - (t0 or 0.0)
    return pl_rel, t_rel, counts


def run_one(job: Job, graph: str, timeout: float, verbose: bool) -> Row:
    row = Row(job.variant, job.seed, job.scale, job.task, run_dir=job.run_dir)
    g = _private_graph(graph, job)
    cmd = [os.path.join(ROOT, ".venv", "bin", "atlas-flow"), "mission", g, "--task", job.task,
           "--run-dir", job.run_dir, "--timeout", str(timeout)]
    for s in job.sets:
        cmd += ["--set", s]
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), HF_HUB_OFFLINE="1")
    if PYTHONPATH:
        env["PYTHONPATH"] = PYTHONPATH + os.pathsep + env.get("PYTHONPATH", "")
    if verbose:
        print("$", " ".join(shlex.quote(c) for c in cmd), flush=True)
    t0 = time.monotonic()
    # the operators run as `python -m atlas_flow.runner`, which puts the working directory first on
    # sys.path: a --tree run must run there, or it would import this checkout's code
    with open(os.path.join(job.run_dir, "mission.out"), "w") as out:
        subprocess.run(cmd, cwd=PYTHONPATH or ROOT, env=env, stdout=out, stderr=subprocess.STDOUT,
                       timeout=timeout + 120)
    row.wall_s = time.monotonic() - t0
    path = os.path.join(job.run_dir, "summary.json")
    if not os.path.exists(path):
        row.reason = "no summary (see mission.out)"
        return row
    with open(path) as f:
        s = json.load(f)
    row.success, row.sp, row.pl = bool(s["success"]), float(s["shortest_path_m"]), float(s["path_length_m"])
    row.sp_pl, row.collisions, row.sim_s = float(s["sp_pl"]), int(s["collisions"]), float(s["sim_s"])
    row.reason = s.get("reason", "")
    if row.success and math.isfinite(row.sp):
        row.spl = min(1.0, row.sp / max(row.pl, 1e-6))
    mc = os.path.join(job.run_dir, "mission.mcap")
    if os.path.exists(mc):
        try:
            row.pl_at_rel, row.t_at_rel, row.plans = analyse(mc)
        except Exception as e:       # a broken recording must not lose the row
            row.reason += f" (analysis failed: {e})"
    return row


def format_rows(rows: list[Row]) -> str:
    hdr = f"{'variant':<12} {'seed':>4} {'scale':>5} {'task':<22} {'ok':>3} {'SP':>5} {'PL':>6} {'SP/PL':>5} {'SPL*':>5} " \
          f"{'coll':>4} {'sim_s':>6} {'wall_s':>6} {'PL@rel':>6} {'t@rel':>5}  plans / reason"
    out = [hdr, "-" * len(hdr)]
    for r in rows:
        plans = " ".join(f"{k}:{v}" for k, v in sorted(r.plans.items()))
        out.append(f"{r.variant:<12} {r.seed:>4} {r.scale:>5.1f} {r.task:<22} {'yes' if r.success else 'NO':>3} "
                   f"{r.sp:>5.1f} {r.pl:>6.1f} {r.sp_pl:>5.2f} {r.spl:>5.2f} {r.collisions:>4} {r.sim_s:>6.0f} {r.wall_s:>6.0f} "
                   f"{r.pl_at_rel:>6.1f} {r.t_at_rel:>5.0f}  {plans}{'  ' + r.reason if r.reason else ''}")
    by: dict[str, list[Row]] = {}
    for r in rows:
        by.setdefault(r.variant, []).append(r)
    out.append("")
    for v, rs in by.items():
        n = len(rs)
        succ = sum(r.success for r in rs)
        mean = sum(r.sp_pl for r in rs) / max(1, n)
        mean_fix = sum(r.spl for r in rs) / max(1, n)
        coll = sum(max(0, r.collisions) for r in rs)
        out.append(f"{v:<12} runs {n}  success {succ}/{n} ({100 * succ / max(1, n):.0f} %)  mean SP/PL {mean:.2f} (SPL* {mean_fix:.2f})  "
                   f"collisions {coll}  mean sim {sum(r.sim_s for r in rs if r.sim_s == r.sim_s) / max(1, n):.0f} s")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--graph", default=os.path.join(ROOT, "graphs", "sim_indoor.yaml"))
    ap.add_argument("--seeds", default="0,1,2,3")
    ap.add_argument("--scale", type=float, default=0.4)
    ap.add_argument("--tasks", default=DEFAULT_TASKS, help="';'-separated prompts")
    ap.add_argument("--set", "-s", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    help="override for every run (repeatable)")
    ap.add_argument("--variant", action="append", default=[], metavar="NAME=SET1;SET2",
                    help="a named set of overrides on top of --set (repeatable; default: one variant 'base')")
    ap.add_argument("--jobs", "-j", type=int, default=1, help="missions in parallel (2 at most on a shared box)")
    ap.add_argument("--timeout", type=float, default=900.0, help="wall seconds per mission")
    ap.add_argument("--out", default="", help="folder of the runs (default runs/tune/<stamp>)")
    ap.add_argument("--json", default="", help="also write the rows as JSON here")
    ap.add_argument("--skip-missing", action="store_true", default=True,
                    help="skip seed/task pairs whose world has no target (default)")
    ap.add_argument("--record", action="append", default=[], metavar="NODE/OUTPUT",
                    help="record this topic too (e.g. clusterer/local_relevance)")
    ap.add_argument("--tree", default="", help="run the code of this source tree (put first on PYTHONPATH), "
                                               "e.g. a copy of the repository before a change")
    ap.add_argument("--explain", metavar="RUN_DIR", help="replay a recorded run's planner inputs and print "
                                                          "the planner's decisions (no missions are run)")
    ap.add_argument("--window", default="0,1e9", help="with --explain: from,to sim seconds")
    ap.add_argument("-v", "--verbose", action="store_true")
    a = ap.parse_args(argv)
    if a.explain:
        params = {}
        for kv in a.set:
            node, _, rest = kv.partition(".")
            if node == "global_planner":
                k, _, v = rest.partition("=")
                params[k] = yaml.safe_load(v)
        lo, hi = (float(v) for v in a.window.split(","))
        return explain(a.explain, (lo, hi), params)
    global PYTHONPATH
    PYTHONPATH = os.path.abspath(a.tree) if a.tree else ""
    seeds = [int(s) for s in a.seeds.split(",") if s.strip()]
    tasks = [t.strip() for t in a.tasks.split(";") if t.strip()]
    variants: list[tuple[str, list[str]]] = []
    for v in a.variant or ["base="]:
        name, _, sets = v.partition("=")
        variants.append((name or "base", [s.strip() for s in sets.split(";") if s.strip()]))
    out = os.path.abspath(a.out or os.path.join(ROOT, "runs", "tune", time.strftime("%Y%m%d-%H%M%S")))
    a.graph = os.path.abspath(a.graph)
    jobs: list[Job] = []
    for seed in seeds:
        for task in tasks:
            if a.skip_missing and not _has_target(seed, a.scale, task):
                print(f"skip seed {seed} scale {a.scale}: no target for {task!r}", flush=True)
                continue
            for name, sets in variants:
                tag = f"{name}-s{seed}-{a.scale:g}-{task.replace(' ', '_')}"
                jobs.append(Job(name, seed, a.scale, task, list(a.set) + sets, os.path.join(out, tag), list(a.record)))
    print(f"{len(jobs)} missions -> {out}", flush=True)
    rows: list[Row] = []
    with cf.ThreadPoolExecutor(max_workers=max(1, min(a.jobs, 4))) as ex:
        futs = {ex.submit(run_one, j, a.graph, a.timeout, a.verbose): j for j in jobs}
        for f in cf.as_completed(futs):
            r = f.result()
            rows.append(r)
            print(f"done {r.variant} seed {r.seed} {r.task!r}: success={r.success} SP/PL={r.sp_pl:.2f} "
                  f"PL={r.pl:.1f} SP={r.sp:.1f} sim={r.sim_s:.0f}s {r.reason}", flush=True)
    order = {id(j): k for k, j in enumerate(jobs)}
    key = {(j.variant, j.seed, j.task): order[id(j)] for j in jobs}
    rows.sort(key=lambda r: key[(r.variant, r.seed, r.task)])
    print()
    print(format_rows(rows))
    if a.json:
        os.makedirs(os.path.dirname(os.path.abspath(a.json)), exist_ok=True)
        with open(a.json, "w") as f:
            json.dump([asdict(r) for r in rows], f, indent=1, default=float)
    return 0


def explain(run_dir: str, window: tuple[float, float], params: dict) -> int:
    """Replay the planner inputs of a recorded mission into a GlobalPlanner (this checkout)."""
    import numpy as np

    from atlas_flow.harness import Harness
    from atlas_flow.mcapio import McapReader
    from atlas_flow.messages import NDArray, Tick, decode, resolve_type
    from operators.msgs import TaskEmbedding
    from operators.planner.global_operator import GlobalPlanner

    mc = os.path.join(run_dir, "mission.mcap")
    names = {"sim/odom": "odom", "mapper/coverage": "coverage", "clusterer/local_relevance": "local_relevance",
             "clusterer/region_graph": "region_graph"}
    seen: set[str] = set()
    task = ""
    for m in McapReader(mc).messages():
        topic = m.topic.split("/", 2)[-1]
        seen.add(topic)
        if topic == "mission/task" and not task:
            task = decode(resolve_type(m.channel.type_name), m.data).text
    missing = [t for t in names if t not in seen]
    if missing:
        print(f"{mc}: not recorded: {', '.join(missing)} (re-run with --record for each)", file=sys.stderr)
    h = Harness(GlobalPlanner, params, roundtrip=False)
    one = NDArray.of(np.ones(4, np.float32))
    # the planner uses only the task text; the embedding itself is the clusterer's business
    h.feed("task", TaskEmbedding(text=task, embedding=one, negatives=NDArray.of(np.zeros((0, 4), np.float32)),
                                 pca_mean=one, pca_components=NDArray.of(np.eye(4, dtype=np.float32))))
    last, next_tick = None, 5.0
    for m in McapReader(mc).messages():
        name = names.get(m.topic.split("/", 2)[-1])
        if name is None:
            continue
        msg = decode(resolve_type(m.channel.type_name), m.data)
        ts = msg.header.stamp / 1e9
        if ts > window[1]:
            break
        h.feed(name, msg, at_ns=msg.header.stamp)
        if ts >= next_tick:                       # the graph's 0.2 Hz tick
            h.feed("tick", Tick(count=int(ts)), at_ns=msg.header.stamp)
            next_tick += 5.0
        h.take("reference_path"), h.take("local_goal")
        core = h.op.core
        p = core.plan
        if p is None or ts < window[0]:
            continue
        key = (p.kind, p.status, tuple(np.round(p.target, 1)), p.note.split(",")[0])
        if key != last:
            last = key
            where = f"robot ({h.op.robot[0]:.1f}, {h.op.robot[1]:.1f})" if h.op.robot is not None else ""
            deferred = [tuple(round(float(v), 1) for v in d[:2]) for d in core.deferred]
            print(f"{ts:7.1f} [{name:15s}] {p.kind:9s} {p.status:8s} target ({p.target[0]:.1f}, {p.target[1]:.1f}) "
                  f"{where}  {p.note}{'  deferred ' + str(deferred) if deferred else ''}")
    return 0


def _has_target(seed: int, scale: float, task: str) -> bool:
    from operators.sim.groundtruth import region_shortest_path, target_region, world_for
    try:   # the task's one target region, as the mission node scores it
        w = world_for("indoor", seed, scale=scale)
        return math.isfinite(region_shortest_path(w, w.start[:2], target_region(w, task)).length)
    except (KeyError, ValueError):
        return False


if __name__ == "__main__":
    sys.exit(main())
