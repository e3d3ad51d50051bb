"""The machinery the navigation benchmarks share (``tools/eval_nav.py``, ``tools/eval_paper.py``):
the methods compared, one mission run as a result row, and the aggregate over rows.

- ``atlas``: the mission graph as it is;
- ``frontier``: the same graph with ``global_planner.semantic=false`` — the global planner
  ignores the region graph and the local relevance and only explores frontiers (no semantic
  prior). Judge, mapper, local planner, sensing and scoring are the same, so the difference is
  what semantics buys.
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

METHODS: dict[str, list[str]] = {
    "atlas": [],
    "frontier": ["global_planner.semantic=false"],
}


def slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text.lower()).strip("_")


def viewer_nodes(spec) -> set[str]:
    return {n.id for n in spec.nodes if n.operator and n.operator.startswith("operators.viewer")}


def run_graph(graph: str | Path, sets: list[str], run_dir: Path, wall_timeout: float, *,
              keep_viewer: bool = False, verbose: bool = False):
    """Run one mission graph (own zenoh ports, headless unless ``keep_viewer``) with ``sets``;
    returns (MissionResult, wall seconds)."""
    from .graphs import load_mission_graph
    from .run import run_mission

    run_dir.mkdir(parents=True, exist_ok=True)
    spec = load_mission_graph(graph, sets, own_ports=True, write_to=run_dir / "graph.yaml")
    exclude = set() if keep_viewer else viewer_nodes(spec)
    t0 = time.monotonic()
    res = run_mission(spec, run_dir=str(run_dir), timeout_s=wall_timeout, exclude=exclude,
                      console=sys.stdout if verbose else None)
    return res, time.monotonic() - t0


def summary_row(res, wall_s: float) -> dict:
    """The scored numbers of one mission run (from its summary.json), failures included."""
    row = {"exit_code": res.code, "wall_s": round(wall_s, 1), "run_dir": res.run_dir}
    s = res.summary
    if s is None:
        row.update(success=False, sp=math.nan, pl=math.nan, sp_pl=0.0, map_sp=math.nan, collisions=0,
                   sim_s=math.nan, gaussians=0, segments=[],
                   reason=f"no summary (exit {res.code}{', wall timeout' if res.timed_out else ''})")
        return row
    row.update(success=bool(s["success"]), sp=s["shortest_path_m"], pl=s["path_length_m"], sp_pl=s["sp_pl"],
               map_sp=s.get("map_sp_m", math.nan), collisions=int(s["collisions"]), sim_s=s["sim_s"],
               reason=s["reason"], gaussians=s.get("gaussians", 0), submaps=s.get("submaps", 0),
               peak_rss_mb=s.get("peak_rss_mb", 0.0), distance_to_target_m=s.get("distance_to_target_m"),
               segments=s.get("segments", []))
    return row


def aggregate(rows: list[dict]) -> dict:
    """Success rate, SP/PL averaged over ALL runs (a failure counts 0, SPL-style), collisions."""
    n = len(rows)
    ok = [r for r in rows if r["success"]]
    return {
        "missions_total": n,
        "success_rate": len(ok) / n if n else 0.0,
        "sp_pl": sum(r["sp_pl"] for r in rows) / n if n else 0.0,
        "sp_pl_successes": sum(r["sp_pl"] for r in ok) / len(ok) if ok else 0.0,
        "collisions": sum(r["collisions"] for r in rows),
        "missions_with_collisions": sum(1 for r in rows if r["collisions"] > 0),
        "missions": rows,
    }
