"""Soak: missions back to back in one running graph, re-tasked every few minutes, while every
process's resident memory, open file descriptors and queue drops are sampled. A robot that
runs for hours must not grow.

    .venv/bin/python tools/soak.py --minutes 60 --json runs/soak.json --png runs/soak.png
    .venv/bin/python tools/soak.py --minutes 3 --quick              # a short look

The graph (default ``graphs/sim_indoor_retask.yaml``) runs once for the whole soak. Its mission
node gets a long cycle of tasks (``--tasks``) and goes from one to the next when the judge says
yes or after ``--task-limit`` sim seconds, so the robot is re-tasked every few minutes on the map
it keeps building. Every ``--sample-s`` wall seconds the tool reads, per node process: resident
memory and open file descriptors (``/proc`` through psutil; a restarted node is a new process
and is counted as a restart), and from the runners' ``_stats`` the cumulative queue drops.

It prints a table per node and a verdict. **Flat** means, over the second half of the soak
(the first half is warm-up: the map of a small world fills, caches and allocators settle):
resident memory grows by at most ``--rss-slope`` MB per 10 minutes (least-squares slope),
open files change by at most 2, the queue-drop rate does not rise (a ``latest`` queue drops
by design; its rate in the last quarter may not exceed twice that of the first quarter of the
second half plus 10 a minute), and no restart. ``--png`` draws the curves.
Ctrl-C stops the graph within seconds and still writes what was sampled.

``--quick`` runs the CI-sized sensing and mapping (160×120, 3 mapper iterations), and
``--preset oracle`` is the default so that tasks end by success and the robot keeps moving from
task to task (the soak is about the runtime and the operators' memory, not perception).
"""
from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

QUICK_SETS = ["sim.width=160", "sim.height=120", "sim.real_time_factor=1.0", "mapper.iterations=3",
              "encoder.threads=1"]
TASKS = ["find plants", "exit the building", "find cushions"]


def slope_per_10min(ts: list[float], ys: list[float]) -> float:
    """Least-squares slope of ``ys`` over ``ts`` (seconds), per 10 minutes; 0 with < 3 points."""
    n = len(ts)
    if n < 3:
        return 0.0
    mt, my = sum(ts) / n, sum(ys) / n
    var = sum((t - mt) ** 2 for t in ts)
    if var == 0:
        return 0.0
    return 600.0 * sum((t - mt) * (y - my) for t, y in zip(ts, ys)) / var


def verdict(samples: list[dict], rss_slope_mb: float) -> dict:
    """Per node, what the second half of ``samples`` says, and whether everything stayed flat."""
    if len(samples) < 4:
        return {"flat": None, "why": "too few samples", "nodes": {}}
    t_end = samples[-1]["t"]
    half = [s for s in samples if s["t"] >= t_end / 2]
    nodes: dict[str, dict] = {}
    for name in sorted({n for s in samples for n in s["nodes"]}):
        pts = [(s["t"], s["nodes"][name]) for s in half if name in s["nodes"]]
        if len(pts) < 3:
            continue
        ts = [t for t, _ in pts]
        rss = [p["rss_mb"] for _, p in pts]
        fds = [p["fds"] for _, p in pts]
        pids = {p["pid"] for _, p in pts}
        # drops per minute in the first and the last quarter of the second half: a `latest` queue
        # drops by design (a clock, a camera faster than its consumer), so only a rising rate counts
        q = (ts[-1] - ts[0]) / 4
        early = [(t, p["dropped"]) for t, (_, p) in zip(ts, pts) if t <= ts[0] + q]
        late = [(t, p["dropped"]) for t, (_, p) in zip(ts, pts) if t >= ts[-1] - q]
        nodes[name] = {
            "rss_mb_start": round(rss[0], 1), "rss_mb_end": round(rss[-1], 1),
            "rss_mb_per_10min": round(slope_per_10min(ts, rss), 2),
            "fds_min": min(fds), "fds_max": max(fds),
            "drops_per_min_early": round(_rate(early), 2), "drops_per_min_late": round(_rate(late), 2),
            "processes": len(pids),
        }
    bad = [f"{n}: memory +{v['rss_mb_per_10min']} MB/10 min" for n, v in nodes.items()
           if v["rss_mb_per_10min"] > rss_slope_mb]
    bad += [f"{n}: open files {v['fds_min']}..{v['fds_max']}" for n, v in nodes.items()
            if v["fds_max"] - v["fds_min"] > 2]
    bad += [f"{n}: queue drops rising ({v['drops_per_min_early']} → {v['drops_per_min_late']} per min)"
            for n, v in nodes.items() if v["drops_per_min_late"] > 2 * v["drops_per_min_early"] + 10]
    bad += [f"{n}: restarted" for n, v in nodes.items() if v["processes"] > 1]
    return {"flat": not bad, "why": "; ".join(bad) or "flat", "nodes": nodes}


def _rate(points: list[tuple[float, int]]) -> float:
    """Per minute, from the first to the last of (t, cumulative count); a restart resets the count."""
    if len(points) < 2 or points[-1][0] <= points[0][0]:
        return 0.0
    grown = points[-1][1] - points[0][1]
    return 60.0 * (grown if grown >= 0 else points[-1][1]) / (points[-1][0] - points[0][0])


class Sampler:
    """Samples the launcher's children every ``every_s`` wall seconds until stopped."""

    def __init__(self, every_s: float) -> None:
        self.every_s = every_s
        self.samples: list[dict] = []
        self.stop = threading.Event()
        self.tasks_seen: list[str] = []

    def __call__(self, launcher) -> None:
        import psutil

        from atlas_flow.top import LiveStats

        stats = LiveStats(launcher.session, launcher.spec.name)
        t0 = time.monotonic()
        try:
            while not self.stop.is_set() and launcher.exit_code is None:
                latest, _seen = stats.snapshot()
                drops = {st.node: sum(i.dropped for i in st.inputs.values()) for st in latest}
                row: dict = {"t": round(time.monotonic() - t0, 1), "nodes": {}}
                for c in launcher.children:
                    if c.proc is None or c.proc.poll() is not None:
                        continue
                    try:
                        p = psutil.Process(c.proc.pid)
                        row["nodes"][c.node.id] = {"pid": p.pid, "rss_mb": p.memory_info().rss / 2**20,
                                                   "fds": p.num_fds(), "dropped": drops.get(c.node.id, 0),
                                                   "restarts": c.restarts}
                    except psutil.Error:
                        continue
                self.samples.append(row)
                self.stop.wait(self.every_s)
        finally:
            stats.close()


def plot(samples: list[dict], path: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = sorted({n for s in samples for n in s["nodes"]})
    fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    for name in names:
        pts = [(s["t"] / 60, s["nodes"][name]) for s in samples if name in s["nodes"]]
        t = [a for a, _ in pts]
        axes[0].plot(t, [p["rss_mb"] for _, p in pts], label=name)
        axes[1].plot(t, [p["fds"] for _, p in pts], label=name)
        axes[2].plot(t, [p["dropped"] for _, p in pts], label=name)
    for ax, lab in zip(axes, ("resident memory (MB)", "open file descriptors", "queue drops (cumulative)")):
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axes[2].set_xlabel("wall minutes")
    axes[0].legend(fontsize=7, ncol=4)
    axes[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--graph", default=str(ROOT / "graphs" / "sim_indoor_retask.yaml"))
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--tasks", default=",".join(TASKS), help="comma-separated task cycle")
    ap.add_argument("--task-limit", type=float, default=240.0, help="sim seconds before a task is given up")
    ap.add_argument("--sample-s", type=float, default=10.0)
    ap.add_argument("--rss-slope", type=float, default=5.0, help="MB per 10 min that still counts as flat")
    ap.add_argument("--preset", default="oracle", help="sensing preset ('' for the graph's honest sensing)")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE")
    ap.add_argument("--out", default=str(ROOT / "runs" / f"soak-{time.strftime('%Y%m%d-%H%M%S')}"))
    ap.add_argument("--json")
    ap.add_argument("--png")
    args = ap.parse_args(argv)
    from operators.common.headless import headless_offline

    headless_offline()
    from operators.mission.graphs import PRESETS, load_mission_graph, preset_overrides
    from operators.mission.run import exit_code_after_signal, run_mission, stop_on_signals

    if args.preset and args.preset not in PRESETS:
        print(f"soak: unknown preset {args.preset!r} (presets: {', '.join(PRESETS)})", file=sys.stderr)
        return 2
    cycle = [t.strip() for t in args.tasks.split(",") if t.strip()]
    if not cycle:
        print("soak: --tasks names no task", file=sys.stderr)
        return 2
    # more tasks than the soak can finish (no task ends in under 10 wall seconds), so it never runs out
    tasks = [cycle[i % len(cycle)] for i in range(int(args.minutes * 6) + len(cycle))]
    sets = (QUICK_SETS if args.quick else []) + preset_overrides(args.preset) + [
        f"mission.tasks={json.dumps(tasks)}", f"mission.timeout_s={args.task_limit}"] + args.set
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    spec = load_mission_graph(args.graph, sets, own_ports=True, write_to=out / "graph.yaml")
    sampler = Sampler(args.sample_s)
    print(f"[soak] {args.minutes:g} min of {Path(args.graph).name} ({args.preset or 'honest'} sensing), "
          f"tasks cycling {cycle}; sampling every {args.sample_s:g} s", flush=True)
    with stop_on_signals("soak"):
        res = run_mission(spec, run_dir=str(out), timeout_s=args.minutes * 60, exclude={"viewer"}, during=sampler,
                          record=False)
    sampler.stop.set()
    v = verdict(sampler.samples, args.rss_slope)
    s = res.summary or {}
    segments = s.get("segments") or []
    print("\n| node | RSS MB (2nd half start → end) | MB / 10 min | open files | drops / min (early → late) | processes |")
    print("|---|---|---|---|---|---|")
    for n, d in v["nodes"].items():
        print(f"| {n} | {d['rss_mb_start']} → {d['rss_mb_end']} | {d['rss_mb_per_10min']} | "
              f"{d['fds_min']}–{d['fds_max']} | {d['drops_per_min_early']} → {d['drops_per_min_late']} | {d['processes']} |")
    wall = sampler.samples[-1]["t"] if sampler.samples else 0.0
    print(f"\n[soak] {wall / 60:.1f} wall min, {len(sampler.samples)} samples, {len(segments)} tasks scored; "
          f"verdict: {'FLAT' if v['flat'] else 'NOT FLAT' if v['flat'] is False else 'n/a'} ({v['why']})")
    result = {"graph": args.graph, "minutes": args.minutes, "preset": args.preset, "sets": sets,
              "verdict": v, "tasks_scored": len(segments), "samples": sampler.samples}
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=1))
    if args.png and sampler.samples:
        plot(sampler.samples, args.png, f"soak: {Path(args.graph).name}, {wall / 60:.0f} min, "
                                        f"{'flat' if v['flat'] else 'not flat'}")
    return exit_code_after_signal(0 if v["flat"] is not False else 1)


if __name__ == "__main__":
    sys.exit(main())
