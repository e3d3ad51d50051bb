#!/usr/bin/env python
"""Global planner: optimality against exhaustive search, and the time of one plan at paper scale.

1. Optimality.  Random instances of 4–12 submaps (anchors in a square, adjacency radius, random
   budget, sparse or dense utilities).  The branch-and-bound search is compared with an
   exhaustive enumeration of every visiting order (same objective), and, on instances of at most
   7 submaps, with a brute force over every walk in the submap graph (checks that searching
   orders over shortest paths loses nothing).  Gap = (exhaustive - planner) / exhaustive.
2. Timing.  A region graph of 379 submaps × 4 regions (× 3 leaves each; the paper's largest
   run) on a building-like layout; one full plan = scores → submap graph → budgeted search →
   Dijkstra over regions → reference path.  Realistic relevance (a few relevant objects among
   indifferent ones) and a dense worst case (every submap above the threshold).  Target 50 ms.

    .venv/bin/python tools/bench_global_planner.py --json runs/bench_global_planner.json
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np
import yaml

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from operators.msgs import RegionGraph, RegionNode, SubmapNode  # noqa: E402
from operators.planner.global_core import GlobalConfig, GlobalPlannerCore  # noqa: E402
from operators.planner.global_operator import GlobalPlanner  # noqa: E402
from operators.planner.global_planner import (budgeted_search, build_submap_graph, exhaustive_search,  # noqa: E402
                                              exhaustive_walks, walk_utility)


def optimality(instances: int, rng: np.random.Generator) -> dict:
    gaps, walk_gaps, times_bb, times_ex, over_budget, not_opt = [], [], [], [], 0, 0
    for _ in range(instances):
        m = int(rng.integers(4, 13))
        side = float(rng.uniform(8, 20))
        anchors = rng.uniform(0, side, size=(m, 2))
        adj = float(rng.uniform(4, 9))
        dense = rng.uniform() < 0.5
        u = rng.uniform(0.05, 1.0, m) * (rng.uniform(size=m) < (0.9 if dense else 0.35))
        budget = float(rng.uniform(8, 30))
        L = float(rng.uniform(5, 30))
        start = int(rng.integers(m))
        sd = float(rng.uniform(0, 1.5))
        g = build_submap_graph(anchors, adj)
        t0 = time.perf_counter()
        r = budgeted_search(g, u, start, sd, budget, L)
        times_bb.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        e = exhaustive_search(g, u, start, sd, budget, L)
        times_ex.append(time.perf_counter() - t0)
        wu, wl = walk_utility(g, r.path, u, sd, L)
        over_budget += int(wl > budget + 1e-9)
        not_opt += int(not r.optimal)
        gaps.append((e.utility - r.utility) / e.utility if e.utility > 0 else 0.0)
        if m <= 7:
            bw, _ = exhaustive_walks(g, u, start, sd, min(budget, 14.0), L)
            r2 = budgeted_search(g, u, start, sd, min(budget, 14.0), L)
            walk_gaps.append((bw - r2.utility) / bw if bw > 0 else 0.0)
    return {"instances": instances, "mean_gap": float(np.mean(gaps)), "worst_gap": float(np.max(gaps)),
            "walk_instances": len(walk_gaps), "walk_worst_gap": float(np.max(walk_gaps)) if walk_gaps else 0.0,
            "over_budget": over_budget, "not_proven_optimal": not_opt,
            "planner_ms_mean": 1e3 * float(np.mean(times_bb)), "exhaustive_ms_mean": 1e3 * float(np.mean(times_ex))}


def building_graph(n_submaps: int, rng: np.random.Generator, relevant_frac: float, dense: bool) -> RegionGraph:
    """Anchors ~3 m apart on a jittered grid with holes (rooms and corridors), 4 regions per submap,
    3 leaves per region; scores are leaf sums as the clusterer sends them."""
    side = int(np.ceil(np.sqrt(n_submaps * 1.3)))
    cells = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)
    keep = rng.permutation(len(cells))[:n_submaps]
    anchors = cells[np.sort(keep)] * 3.0 + rng.normal(0, 0.4, (n_submaps, 2))
    subs, regs, nid = [], [], 0
    for sid, a in enumerate(anchors):
        root = nid
        nid += 1
        kids, total = [], 0.0
        for _ in range(4):
            rid = nid
            nid += 1
            if dense:
                rel = float(rng.uniform(0.62, 1.0))
            else:
                rel = float(rng.uniform(0.7, 0.95)) if rng.uniform() < relevant_frac else float(rng.normal(0.5, 0.03))
            pos = [float(a[0] + rng.normal(0, 0.8)), float(a[1] + rng.normal(0, 0.8)), 0.5]
            leaves = []
            for _ in range(3):
                regs.append(RegionNode(id=nid, submap_id=sid, level=2, parent=rid, position=pos, score=rel))
                leaves.append(nid)
                nid += 1
            regs.append(RegionNode(id=rid, submap_id=sid, level=1, parent=root, children=leaves, position=pos,
                                   score=3 * rel))
            kids.append(rid)
            total += 3 * rel
        regs.append(RegionNode(id=root, submap_id=sid, level=0, children=kids, position=[float(a[0]), float(a[1]), 0.0],
                               score=total))
        subs.append(SubmapNode(id=sid, anchor=[float(a[0]), float(a[1]), 0.0], score=total, root=root))
    return RegionGraph(submaps=subs, regions=regs, task="bench")


def timing(n_submaps: int, repeats: int, rng: np.random.Generator, dense: bool, cfg: GlobalConfig) -> dict:
    graph = building_graph(n_submaps, rng, 0.03, dense)
    core = GlobalPlannerCore(cfg)
    robot = np.array([graph.submaps[0].anchor[0] + 0.3, graph.submaps[0].anchor[1] - 0.2, 0.0])
    ts, tc, cpu, last = [], [], [], None
    for _ in range(repeats):
        core._cached_table = None              # a new region graph: its score table is rebuilt
        t0, c0 = time.perf_counter(), time.process_time()
        last = core.relevance_plan(graph, robot, None, "bench")
        ts.append(1e3 * (time.perf_counter() - t0))
        cpu.append(1e3 * (time.process_time() - c0))
        t0 = time.perf_counter()
        core.relevance_plan(graph, robot, None, "bench")      # same graph, table cached
        tc.append(1e3 * (time.perf_counter() - t0))
    note = last.note if last is not None else "no plan"
    return {"submaps": n_submaps, "regions": len(graph.regions), "median_ms": float(np.median(ts)),
            "max_ms": float(np.max(ts)), "cpu_median_ms": float(np.median(cpu)),
            "cached_table_median_ms": float(np.median(tc)),
            "utility": float(last.utility) if last else 0.0,
            "waypoints": int(len(last.path)) if last else 0, "note": note}


def graph_config(path: str, node: str) -> GlobalConfig:
    """The global planner's settings as the graph file runs them."""
    with open(path) as f:
        nodes = {n.get("id"): n for n in (yaml.safe_load(f) or {}).get("nodes", [])}
    if node not in nodes:
        raise SystemExit(f"{path}: no node {node!r} (nodes: {', '.join(sorted(map(str, nodes)))})")
    return GlobalPlanner.parse_params(nodes[node].get("params") or {})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--instances", type=int, default=300)
    ap.add_argument("--submaps", type=int, default=379)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default="")
    ap.add_argument("--graph", default=os.path.join(os.path.dirname(__file__), "..", "graphs", "sim_indoor.yaml"),
                    help="the settings are the global planner's in this graph (its params over the defaults)")
    ap.add_argument("--node", default="global_planner")
    args = ap.parse_args(argv)
    cfg = graph_config(args.graph, args.node)
    rng = np.random.default_rng(args.seed)
    opt = optimality(args.instances, rng)
    print(f"optimality on {opt['instances']} random instances of 4-12 submaps:")
    print(f"  gap vs exhaustive (orders): mean {opt['mean_gap']:.2e}  worst {opt['worst_gap']:.2e}   "
          f"over budget: {opt['over_budget']}   not proven optimal: {opt['not_proven_optimal']}")
    print(f"  gap vs brute force over walks ({opt['walk_instances']} instances <= 7 submaps): "
          f"worst {opt['walk_worst_gap']:.2e}")
    print(f"  mean time: planner {opt['planner_ms_mean']:.2f} ms, exhaustive {opt['exhaustive_ms_mean']:.2f} ms")
    out = {"optimality": opt, "timing": {}}
    for name, dense in (("realistic", False), ("dense", True)):
        t = timing(args.submaps, args.repeats, rng, dense, cfg)
        out["timing"][name] = t
        ok = "ok" if t["median_ms"] <= 50 else "OVER 50 ms"
        print(f"plan on {t['submaps']} submaps ({t['regions']} region nodes), {name} relevance: "
              f"median {t['median_ms']:.1f} ms (CPU {t['cpu_median_ms']:.1f} ms), max {t['max_ms']:.1f} ms [{ok}]; "
              f"same graph again "
              f"{t['cached_table_median_ms']:.1f} ms  ({t['note']})")
    out["settings"] = {"graph": os.path.relpath(args.graph), "relevance_threshold": cfg.relevance_threshold,
                       "budget_m": cfg.budget_m, "adjacency_m": cfg.adjacency_m, "distance_scale_m": cfg.distance_scale_m,
                       "max_expansions": cfg.max_expansions, "max_targets": cfg.max_targets,
                       "cpu": platform.processor() or platform.machine(), "cpus": os.cpu_count()}
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
        print(f"json: {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
