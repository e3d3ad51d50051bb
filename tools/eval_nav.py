"""Navigation benchmark: ATLAS against a semantic-blind frontier explorer, same worlds, same judge.

    .venv/bin/python tools/eval_nav.py --worlds indoor,outdoor --seeds 1,2,3 --json runs/eval_nav.json
    .venv/bin/python tools/eval_nav.py --worlds indoor --seeds 1,2 --tasks "find cushions,find plants"
    .venv/bin/python tools/eval_nav.py --worlds outdoor --seeds 1 --scale outdoor=0.6 --dry-run
    .venv/bin/python tools/eval_nav.py --jobs 2 --set outdoor:mission.timeout_s=400

Each mission is a real run of the world's mission graph (``graphs/sim_indoor.yaml``,
``graphs/sim_outdoor.yaml``), headless (no viewer), on zenoh ports of its own, with the world's
seed (and ``--scale``) set on the ``sim`` and ``mission`` nodes and one task. Every (world, seed,
task) runs twice, back to back:

- ``atlas``: the graph as it is;
- ``frontier``: the same graph with ``global_planner.semantic=false`` — the global planner ignores
  the region graph and the local relevance and only explores frontiers (its explorer: reachable
  frontiers by path length, nearest first with an information-gain weight, no semantic prior).
  The judge, the mapper, the local planner and the scoring are the same, so the difference is
  what semantics buys.

Scoring is the mission node's (ground truth of the simulator), with one target region per task
(its target instances, the task's radius, line of sight): success = the judge said yes while the
robot was inside that region, before the task's sim-time limit; SP = the ground-truth shortest
path from the start into the same region; SP/PL per mission on success (capped at 1), 0 on
failure, averaged over all missions (SPL-style); collisions summed. The machinery (methods, one
run, aggregate) is shared with ``tools/eval_paper.py`` in ``operators/mission/bench.py``. Tasks whose target
cannot be reached from the start of a world are skipped (and listed). Results are written after
every mission, so an interrupted run keeps what it measured: Ctrl-C (or SIGTERM) stops the running
missions within seconds, processes included, starts no new one, and exits 130 with the missions
that ended before it (a stopped mission is not counted); a second Ctrl-C kills at once.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import math
import os
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

GRAPHS = {"indoor": "graphs/sim_indoor.yaml", "outdoor": "graphs/sim_outdoor.yaml"}
DEFAULT_TASKS = {"indoor": ["find cushions"], "outdoor": ["find the parking lot"]}
from operators.mission.bench import METHODS, aggregate, run_graph, slug, summary_row  # noqa: E402
from operators.mission.run import exit_code_after_signal, interrupted, stop_on_signals  # noqa: E402

GOALS = {"success_rate": 0.90, "sp_pl": 0.75, "ratio": 1.5}


def _pairs(text: str | None) -> dict[str, str]:
    out = {}
    for item in filter(None, (text or "").split(",")):
        k, eq, v = item.partition("=")
        if not eq:
            raise SystemExit(f"eval_nav: expected WORLD=VALUE, got {item!r}")
        out[k.strip()] = v.strip()
    return out


def tasks_for(world: str, tasks: list[str] | None) -> list[str]:
    """The tasks of ``tasks`` that belong to ``world`` (catalogue tasks name their worlds)."""
    from operators.sim.groundtruth import task_for

    if not tasks:
        return list(DEFAULT_TASKS[world])
    out = []
    for t in tasks:
        cat = task_for(t)
        if cat is None or world in cat.worlds:
            out.append(t)
    return out


def graph_world(path: str) -> tuple[float, int]:
    """(scale, seed) the graph's sim node uses."""
    from atlas_flow.graph import load_graph

    spec = load_graph(path)
    p = spec.node("sim").params
    return float(p.get("scale", 1.0)), int(p.get("seed", 0))


def shortest(world: str, seed: int, scale: float, task: str) -> float:
    from operators.sim import groundtruth as gt

    w = gt.world_for(world, seed, scale)
    try:   # into the task's one target region, as the mission node scores it
        return float(gt.region_shortest_path(w, w.start[:2], gt.target_region(w, task)).length)
    except (KeyError, ValueError):
        return math.inf


def sets_for(world: str, sets: list[str]) -> list[str]:
    """The ``--set`` overrides for one world: plain ones, and ``WORLD:NODE.PARAM=VALUE`` ones of it."""
    out = []
    for item in sets:
        head, sep, rest = item.partition(":")
        if sep and head in GRAPHS and "=" not in head:
            if head == world:
                out.append(rest)
        else:
            out.append(item)
    return out


def run_one(method: str, world: str, seed: int, scale: float, task: str, graph: str, out_dir: Path,
            extra_sets: list[str], wall_timeout: float, keep_viewer: bool, verbose: bool) -> dict:
    from operators.mission.graphs import world_overrides

    run_dir = out_dir / f"{method}-{world}-s{seed}-{slug(task)}"
    sets = world_overrides(world, seed, scale) + [f"mission.tasks={json.dumps([task])}"] + METHODS[method] + \
        sets_for(world, extra_sets)
    res, wall = run_graph(ROOT / graph, sets, run_dir, wall_timeout, keep_viewer=keep_viewer, verbose=verbose)
    row = {"method": method, "world": world, "seed": seed, "scale": scale, "task": task}
    row.update(summary_row(res, wall))
    row.pop("segments", None)
    return row


def report(result: dict) -> str:
    lines = [f"{'method':9} {'world':8} {'seed':>4} {'task':28} {'ok':>3} {'SP m':>6} {'PL m':>6} {'SP/PL':>5} "
             f"{'coll':>4} {'sim s':>6} {'wall s':>6}  reason"]
    for m in METHODS:
        for r in result.get(m, {}).get("missions", []):
            lines.append(f"{r['method']:9} {r['world']:8} {r['seed']:>4} {r['task'][:28]:28} {'yes' if r['success'] else 'no':>3} "
                         f"{r['sp']:6.1f} {r['pl']:6.1f} {r['sp_pl']:5.2f} {r['collisions']:4d} {r['sim_s']:6.0f} "
                         f"{r['wall_s']:6.0f}  {r['reason'][:60]}")
    lines.append("")
    lines.append(f"{'method':9} {'missions':>8} {'success':>8} {'SP/PL':>6} {'SP/PL (ok)':>10} {'collisions':>10}")
    for m in METHODS:
        a = result.get(m)
        if a:
            lines.append(f"{m:9} {a['missions_total']:8d} {a['success_rate']:8.0%} {a['sp_pl']:6.2f} "
                         f"{a['sp_pl_successes']:10.2f} {a['collisions']:10d}")
    a, f = result.get("atlas"), result.get("frontier")
    if a and f and a["missions_total"]:
        ratio = a["sp_pl"] / f["sp_pl"] if f["sp_pl"] > 0 else math.inf
        result["sp_pl_ratio"] = ratio
        lines.append("")
        lines.append(f"goals: success >= {GOALS['success_rate']:.0%}: {'PASS' if a['success_rate'] >= GOALS['success_rate'] else 'FAIL'}"
                     f" ({a['success_rate']:.0%});  SP/PL >= {GOALS['sp_pl']}: {'PASS' if a['sp_pl'] >= GOALS['sp_pl'] else 'FAIL'}"
                     f" ({a['sp_pl']:.2f});  >= {GOALS['ratio']}x frontier: {'PASS' if ratio >= GOALS['ratio'] else 'FAIL'}"
                     f" ({ratio:.2f}x);  zero collisions: {'PASS' if a['collisions'] == 0 else 'FAIL'} ({a['collisions']})")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worlds", default="indoor,outdoor")
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--tasks", help="comma-separated task prompts (default: find cushions / find the parking lot); "
                                    "each runs in the worlds its catalogue entry names")
    ap.add_argument("--scale", help="WORLD=SCALE,... (default: the graph's)")
    ap.add_argument("--graph", help="WORLD=PATH,... mission graph per world (default: graphs/sim_<world>.yaml)")
    ap.add_argument("--methods", default="atlas,frontier")
    ap.add_argument("--set", "-s", action="append", default=[], metavar="[WORLD:]NODE.PARAM=VALUE",
                    help="extra override for every mission (both methods), or only for WORLD's")
    ap.add_argument("--wall-timeout", type=float, default=1800.0, help="wall-clock limit per mission, s")
    ap.add_argument("--out", help="directory of the runs (default runs/eval_nav-<stamp>)")
    ap.add_argument("--json", help="write the results here (also written as results.json in --out)")
    ap.add_argument("--keep-viewer", action="store_true", help="keep the graphs' viewer node (writes .rrd files)")
    ap.add_argument("--dry-run", action="store_true", help="list the missions with their shortest paths and stop")
    ap.add_argument("--jobs", "-j", type=int, default=1,
                    help="missions at a time (each is a whole graph; the sim waits for its mapper, so missions "
                         "sharing the cores run slower in wall time, not worse)")
    ap.add_argument("--verbose", "-v", action="store_true")
    args = ap.parse_args(argv)

    from operators.common.headless import headless_offline

    headless_offline()
    os.chdir(ROOT)
    worlds = [w for w in args.worlds.split(",") if w]
    bad = [w for w in worlds if w not in GRAPHS]
    if bad:
        raise SystemExit(f"eval_nav: unknown world(s) {bad} (indoor, outdoor)")
    methods = [m for m in args.methods.split(",") if m]
    if any(m not in METHODS for m in methods):
        raise SystemExit(f"eval_nav: methods are {', '.join(METHODS)}")
    seeds = [int(s) for s in args.seeds.split(",") if s]
    tasks = [t.strip() for t in args.tasks.split(",")] if args.tasks else None
    graphs = {**GRAPHS, **_pairs(args.graph)}
    scales = {w: float(v) for w, v in _pairs(args.scale).items()}

    plan, skipped = [], []
    for w in worlds:
        scale = scales.get(w, graph_world(graphs[w])[0])
        for seed in seeds:
            for t in tasks_for(w, tasks):
                sp = shortest(w, seed, scale, t)
                (plan if math.isfinite(sp) else skipped).append((w, seed, scale, t, sp))
    for w, seed, scale, t, sp in plan:
        print(f"mission {w:8} seed {seed} scale {scale:.2f}  {t!r:40} SP {sp:6.1f} m")
    for w, seed, scale, t, _ in skipped:
        print(f"skipped {w:8} seed {seed} scale {scale:.2f}  {t!r:40} (no reachable target from the start)")
    if args.dry_run or not plan:
        return 0

    out = Path(args.out or ROOT / "runs" / f"eval_nav-{time.strftime('%Y%m%d-%H%M%S')}")
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(i, m, w, seed, scale, t) for i, (w, seed, scale, t, _) in enumerate(plan) for m in methods]
    done: dict[tuple[int, str], dict] = {}
    lock = threading.Lock()
    result: dict = {}

    def one(job) -> None:
        nonlocal result
        i, m, w, seed, scale, t = job
        if interrupted():
            return
        print(f"[eval_nav] {m}: {w} seed {seed} {t!r} ...", flush=True)
        r = run_one(m, w, seed, scale, t, graphs[w], out, args.set, args.wall_timeout, args.keep_viewer, args.verbose)
        if interrupted():   # stopped from outside: not a result
            print(f"[eval_nav]   {m} {w} seed {seed}: interrupted, not counted", flush=True)
            return
        print(f"[eval_nav]   {m} {w} seed {seed}: {'success' if r['success'] else 'FAILED'}: SP {r['sp']:.1f} m, "
              f"PL {r['pl']:.1f} m, SP/PL {r['sp_pl']:.2f}, {r['collisions']} collisions, {r['wall_s']:.0f} s wall "
              f"({r['reason']})", flush=True)
        with lock:      # rows in plan order whatever order they finish in; written after every mission
            done[(i, m)] = r
            result = {m2: aggregate([done[k] for k in sorted(done) if k[1] == m2]) for m2 in methods}
            result["skipped"] = [{"world": w2, "seed": s2, "scale": sc2, "task": t2} for w2, s2, sc2, t2, _ in skipped]
            for path in filter(None, [out / "results.json", args.json]):
                Path(path).write_text(json.dumps(result, indent=2, default=float))

    with stop_on_signals("eval_nav"), cf.ThreadPoolExecutor(max(1, args.jobs)) as pool:
        for f in [pool.submit(one, j) for j in jobs]:
            f.result()
    if interrupted():
        print(f"\n[eval_nav] interrupted: {len(done)} mission(s) ended before it; results so far in "
              f"{out / 'results.json'}" if done else "\n[eval_nav] interrupted before any mission ended", flush=True)
        if done:
            print("\n" + report(result))
        return exit_code_after_signal(130)
    text = report(result)
    print("\n" + text)
    for path in filter(None, [out / "results.json", args.json]):
        Path(path).write_text(json.dumps(result, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
