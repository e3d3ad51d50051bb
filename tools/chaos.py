"""Chaos benchmark: kill each operator of the default mission with SIGKILL, mid-mission, and see
what the runtime and the operators make of it.

    .venv/bin/python tools/chaos.py --json runs/chaos.json                 # every node + the recorder
    .venv/bin/python tools/chaos.py --nodes mapper,_recorder --quick --seed 3
    .venv/bin/python tools/chaos.py --quick --preset oracle --json runs/chaos.json  # a mission that succeeds unharmed

For each victim it runs the mission graph (its own zenoh ports, headless), waits until the robot
is under way and the sim clock passes a moment drawn from ``--seed`` (``--kill-after`` range),
sends SIGKILL to that node's process and measures:

- ``restart_s``: wall seconds from the kill until the node is heard again (any sample on its key
  space, its runner's statistics included), or until its new process is up for nodes that
  publish nothing; ``null`` when it never came back;
- ``restored``: what the restarted node says in its log it restored (e.g. the mapper's checkpoint);
- ``mission_success``: the mission's own verdict (scored on ground truth by the mission node).

For the recorder (``_recorder``) it counts what the recorded topics carried before the kill (a
subscriber of its own) and how much of it the killed file still gives to the official ``mcap``
reader: ``{"messages_before_kill", "messages_readable", "readable_fraction", "lost_s"}``.
The restarted recorder writes a new file; the killed one is read as it was left.

Ctrl-C (or SIGTERM) stops the running mission within seconds, its processes included, runs no
further victim, prints the table of the kills done before it and exits 130; a second Ctrl-C kills
at once.

``launcher:robot`` runs the split graph (``--split-graph``) as two launchers on this machine,
SIGKILLs the robot machine's launcher mid-mission (its processes die with it) and starts it
again on the same run directory, as a supervisor would; the mission runs on the gpu side here.
Where the restarted side's time goes is written to ``<out>/launcher-<machine>/startup-<machine>.txt``
(``<wall ns> <pid> <label>`` per start-up step: a new launcher imports every operator to check
the graph, seconds on a loaded machine).
"""
from __future__ import annotations

import argparse
import fnmatch
import json
import os
import random
import signal
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

QUICK_SETS = ["sim.width=160", "sim.height=120", "sim.real_time_factor=1.0", "mapper.iterations=3",
              "mission.timeout_s=300"]


def _env() -> None:
    from operators.common.headless import headless_offline

    headless_offline()


class Listener:
    """Counts samples per topic key (and the newest wall time per node) over the whole graph."""

    def __init__(self, spec, patterns: list[str] | None = None, machine: str | None = None) -> None:
        from atlas_flow.graph import endpoints_for
        from atlas_flow.transport import open_session

        self.prefix = f"atlas/{spec.name}/"
        self.patterns = patterns
        self.lock = threading.Lock()
        self.count = 0                          # samples on recorded topics
        self.stamps: list[tuple[int, int]] = []  # (wall ns, count) once a second, to count from a moment
        self.heard: dict[str, float] = {}       # node -> wall time of its newest sample
        self.pids: dict[str, int] = {}          # node -> pid in its newest diagnostics
        self.up: dict[int, float] = {}          # pid -> wall time of its first diagnostics
        self.session = open_session(endpoints_for(spec, machine, role="tool"))
        self.sub = self.session.declare_subscriber(self.prefix + "**", self._on)

    def _on(self, sample) -> None:
        key = str(sample.key_expr)
        rel = key[len(self.prefix):]
        node = rel.split("/", 1)[0]
        now = time.monotonic()
        pid = None
        if rel.endswith("/_diag"):
            from atlas_flow.messages import Diagnostics, decode

            try:
                pid = decode(Diagnostics, sample.payload.to_bytes()).pid
            except Exception:
                pid = None
        with self.lock:
            self.heard[node] = now
            if pid:
                self.pids[node] = pid
                self.up.setdefault(pid, now)
            if self.patterns is not None and any(fnmatch.fnmatchcase(rel, p) for p in self.patterns):
                self.count += 1
                t = time.time_ns()
                if not self.stamps or t - self.stamps[-1][0] >= 100_000_000:
                    self.stamps.append((t, self.count - 1))

    def count_at(self, wall_ns: int) -> int:
        """Samples counted before ``wall_ns`` (to 0.1 s)."""
        with self.lock:
            return max([c for t, c in self.stamps if t <= wall_ns], default=0)

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


def _restored(log: Path, since_bytes: int) -> str:
    if not log.exists():
        return ""
    text = log.read_bytes()[since_bytes:].decode(errors="replace")
    own, latched = [], []
    for ln in text.splitlines():
        if "restored latched input" in ln:   # the runtime's line: "restart N: restored latched input X from Y"
            latched.append(ln.split("restored latched input", 1)[1].split(" from ", 1)[0].strip())
        elif "restored" in ln:                # the operator's own: what its checkpoint gave back
            own.append(ln.split("restored", 1)[1].strip(" :")[:160])
    parts = own[-1:] + ([f"latched inputs: {', '.join(latched)}"] if latched else [])
    return "; ".join(parts)


def _readable(path: str, t0_ns: int, t1_ns: int) -> tuple[int, int | None]:
    """Messages received in [t0_ns, t1_ns] (log time: the recorder's wall clock) that the
    official mcap reader still gets from ``path``, and the newest log time it gets at all."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    # the stream reader, as for any file without its summary: the seeking reader needs the footer
    # that a killed recorder never wrote
    n, last = 0, None
    try:
        with open(path, "rb") as f:
            for rec in StreamReader(f).records:
                if isinstance(rec, Message):
                    n += t0_ns <= rec.log_time <= t1_ns
                    last = rec.log_time if last is None else max(last, rec.log_time)
    except Exception:   # a file cut by SIGKILL ends somewhere in a chunk: what came before counts
        pass
    return n, last


def _wait_under_way(spec, machine: str | None, launcher, stop: threading.Event, t_kill_s: float,
                    timeout_s: float) -> None:
    """Until the mission's sim clock passes ``t_kill_s`` with the robot 0.3 m under way (robot-side
    status, watched until ``stop``), the mission ends, or ``timeout_s``."""
    from operators.mission.live import StatusBoard, watch

    board = StatusBoard()
    threading.Thread(target=watch, args=(spec, stop), daemon=True,
                     kwargs={"out": open(os.devnull, "w"), "board": board, "machine": machine}).start()
    end = time.monotonic() + timeout_s
    while launcher.exit_code is None and time.monotonic() < end and \
            not (board.sim_s >= t_kill_s and board.distance_m >= 0.3):
        time.sleep(0.2)


def kill_one(graph: str, victim: str, sets: list[str], t_kill_s: float, run_dir: Path, timeout_s: float) -> dict:
    from operators.mission.graphs import load_mission_graph
    from operators.mission.run import run_mission

    run_dir.mkdir(parents=True, exist_ok=True)
    spec = load_mission_graph(graph, sets, own_ports=True, write_to=run_dir / "graph.yaml")
    rec = spec.file.record
    patterns = rec.profile_topics() if rec is not None else []
    out: dict = {"node": victim, "kill_at_sim_s": round(t_kill_s, 1)}

    def chaos(launcher) -> None:
        stop = threading.Event()
        listener = Listener(spec, patterns)
        out["listen_ns"] = time.time_ns() + 1_000_000_000   # a second for its subscription to take
        try:
            _wait_under_way(spec, None, launcher, stop, t_kill_s, timeout_s)
            child = next((c for c in launcher.children if c.node.id == victim), None)
            if child is None or child.proc is None or child.proc.poll() is not None or launcher.exit_code is not None:
                out["error"] = "the mission ended (or the node was not running) before the kill"
                return
            log = Path(launcher.run_dir) / "logs" / f"{victim}.log"
            log_size = log.stat().st_size if log.exists() else 0
            before = listener.count - listener.count_at(out["listen_ns"])
            old_pid = child.proc.pid
            t0 = time.monotonic()
            out["kill_ns"] = time.time_ns()
            os.kill(old_pid, signal.SIGKILL)
            out["killed_pid"] = old_pid
            restart = None
            while time.monotonic() - t0 < 60 and launcher.exit_code is None:
                alive = child.proc is not None and child.proc.pid != old_pid and child.proc.poll() is None
                heard = listener.heard.get(victim, 0.0) > t0 + 0.05
                publishes = bool(spec.node(victim).outputs) if victim != "_recorder" else False
                if alive and (heard or not publishes):
                    restart = time.monotonic() - t0
                    break
                time.sleep(0.02)
            out["restart_s"] = round(restart, 3) if restart is not None else None
            out["restarts"] = child.restarts
            time.sleep(3.0)             # let it say what it restored
            out["restored"] = _restored(log, log_size)
            if victim == "_recorder":
                out["messages_before_kill"] = before
                out["recording"] = getattr(launcher, "recording_path", "")
        finally:
            listener.close()
            stop.set()

    wall0 = time.monotonic()
    res = run_mission(spec, run_dir=str(run_dir), timeout_s=timeout_s, exclude={"viewer"}, during=chaos)
    s = res.summary or {}
    out["mission_success"] = bool(s.get("success"))
    out["mission_reason"] = s.get("reason", "no summary written")
    out["wall_s"] = round(time.monotonic() - wall0, 1)
    if victim == "_recorder" and out.get("recording"):
        path = out.pop("recording")
        n, last = _readable(path, out["listen_ns"], out["kill_ns"])
        out["messages_readable"] = n
        before = out.get("messages_before_kill", 0)
        out["readable_fraction"] = round(n / before, 4) if before else None
        out["lost_s"] = round((out["kill_ns"] - last) / 1e9, 2) if last is not None else None
        out["file"] = path
    return out


def kill_launcher(graph: str, machine: str, sets: list[str], t_kill_s: float, run_dir: Path,
                  timeout_s: float) -> dict:
    """The split graph as two launchers; SIGKILL the launcher of ``machine`` mid-mission (its
    processes die with it: parent-death signal) and start it again on the same run directory,
    as a supervisor (systemd) would. The other machine's launcher runs the mission here and
    says whether it still succeeded; ``restart_s``: from the kill until that machine's nodes
    are heard again (each one's diagnostics), ``restored``: what they say they restored."""
    import subprocess

    from operators.mission.graphs import load_mission_graph
    from operators.mission.run import run_mission

    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / "graph.yaml"
    spec = load_mission_graph(graph, sets, own_ports=True, write_to=path)
    machines = sorted({n.machine for n in spec.nodes if n.machine})
    others = [m for m in machines if m != machine]
    if machine not in machines or len(others) != 1:
        return {"node": f"launcher:{machine}", "error": f"{graph} is not a two-machine graph with {machine!r}",
                "mission_success": False, "mission_reason": "not run"}
    theirs = [n.id for n in spec.nodes if n.machine == machine]
    victim_dir = run_dir / machine
    argv = [sys.executable, "-m", "atlas_flow.cli", "run", str(path), "--machine", machine, "--run-dir",
            str(victim_dir), "--no-record"] + [a for x in sets for a in ("--set", x)]
    console = open(run_dir / f"launcher-{machine}.out", "a")
    # where the restarted side's start-up time goes: <wall ns> <pid> <label> per step
    env = {**os.environ, "ATLAS_FLOW_STARTUP_TRACE": str(run_dir / f"startup-{machine}.txt")}
    procs = [subprocess.Popen(argv, cwd=ROOT, stdout=console, stderr=subprocess.STDOUT, start_new_session=True,
                              env=env)]
    out: dict = {"node": f"launcher:{machine}", "kill_at_sim_s": round(t_kill_s, 1)}

    def chaos(launcher) -> None:
        stop = threading.Event()
        listener = Listener(spec, None, machine=others[0])
        try:
            _wait_under_way(spec, others[0], launcher, stop, t_kill_s, timeout_s)
            if launcher.exit_code is not None or procs[0].poll() is not None:
                out["error"] = "the mission ended (or the launcher was gone) before the kill"
                return
            logs = {n: victim_dir / "logs" / f"{n}.log" for n in theirs}
            old = {n: listener.pids.get(n) for n in theirs}   # a node is back when a new process speaks
            sizes = {n: (p.stat().st_size if p.exists() else 0) for n, p in logs.items()}
            t0 = time.monotonic()
            os.kill(procs[0].pid, signal.SIGKILL)
            procs[0].wait(10)
            # a supervisor's restart: the same command, once the old processes have let go of the ports
            for _ in range(50):
                p = subprocess.Popen(argv, cwd=ROOT, stdout=console, stderr=subprocess.STDOUT, start_new_session=True,
                                     env=env)
                try:
                    p.wait(0.3)   # exited at once: a port still taken; try again
                except subprocess.TimeoutExpired:
                    procs.append(p)
                    break
            restart = None
            while time.monotonic() - t0 < 60 and launcher.exit_code is None:
                new = [listener.pids.get(n) for n in theirs]
                if all(p is not None and p != old[n] for n, p in zip(theirs, new)):
                    restart = max(listener.up[p] for p in new if p is not None) - t0
                    out["per_node_s"] = {n: round(listener.up[p] - t0, 3) for n, p in zip(theirs, new) if p}
                    break
                time.sleep(0.02)
            out["restart_s"] = round(restart, 3) if restart is not None else None
            time.sleep(3.0)
            restored = [f"{n}: {r}" for n in theirs if (r := _restored(logs[n], sizes[n]))]
            out["restored"] = "; ".join(restored)
        finally:
            listener.close()
            stop.set()

    wall0 = time.monotonic()
    try:
        res = run_mission(spec, machine=others[0], run_dir=str(run_dir / others[0]), timeout_s=timeout_s,
                          exclude={"viewer"}, during=chaos, record=False)
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(20)
                except subprocess.TimeoutExpired:
                    p.kill()
        console.close()
    s = res.summary or {}
    out["mission_success"] = bool(s.get("success"))
    out["mission_reason"] = s.get("reason", "no summary written")
    out["wall_s"] = round(time.monotonic() - wall0, 1)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--graph", default=str(ROOT / "graphs" / "sim_indoor.yaml"))
    ap.add_argument("--nodes", default="all",
                    help="comma-separated node ids (and _recorder, launcher:robot), or all")
    ap.add_argument("--split-graph", default=str(ROOT / "graphs" / "split_robot_gpu.yaml"),
                    help="the two-machine graph for launcher:<machine>")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--kill-after", default="8,20", help="sim-second range the kill moment is drawn from")
    ap.add_argument("--quick", action="store_true", help="CI-sized mission (160×120, 3 mapper iterations)")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE")
    ap.add_argument("--preset", help="sensing preset, e.g. oracle (ground-truth poses and labels: a mission that "
                    "succeeds without kills, so that a failure after a kill is the kill's doing)")
    ap.add_argument("--timeout", type=float, default=900.0, help="wall seconds per mission")
    ap.add_argument("--out", default=str(ROOT / "runs" / f"chaos-{time.strftime('%Y%m%d-%H%M%S')}"))
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args(argv)
    _env()
    from operators.mission.graphs import load_mission_graph

    spec = load_mission_graph(args.graph)
    split = load_mission_graph(args.split_graph)
    launchers = [f"launcher:{m}" for m in sorted({n.machine for n in split.nodes if n.machine})
                 if m != "gpu"]   # the gpu side runs the mission (and its scoring) in this process
    known = [n.id for n in spec.nodes if n.id != "viewer"] + ["_recorder"] + launchers
    victims = known if args.nodes == "all" else [v for v in args.nodes.split(",") if v]
    bad = [v for v in victims if v not in known]
    if bad:
        print(f"chaos: no node {', '.join(bad)} in {args.graph} (nodes: {', '.join(known)})", file=sys.stderr)
        return 2
    lo, hi = (float(x) for x in args.kill_after.split(","))
    rng = random.Random(args.seed)
    from operators.mission.graphs import PRESETS, preset_overrides

    if args.preset and args.preset not in PRESETS:
        print(f"chaos: unknown preset {args.preset!r} (presets: {', '.join(PRESETS)})", file=sys.stderr)
        return 2
    sets = (QUICK_SETS if args.quick else []) + preset_overrides(args.preset) + args.set
    from operators.mission.run import exit_code_after_signal, interrupted, stop_on_signals

    kills, recorder = [], None
    with stop_on_signals("chaos"):
        for v in victims:
            t = rng.uniform(lo, hi)
            if interrupted():
                break
            print(f"[chaos] killing {v} at ~{t:.1f} sim s ...", flush=True)
            if v.startswith("launcher:"):
                r = kill_launcher(args.split_graph, v.partition(":")[2], sets, t, Path(args.out) / v.replace(":", "-"),
                                  args.timeout)
            else:
                r = kill_one(args.graph, v, sets, t, Path(args.out) / v, args.timeout)
            if interrupted():
                print(f"[chaos] {v}: interrupted, not counted", flush=True)
                break
            _record(v, r, kills)
            if v == "_recorder":
                recorder = {k: r.get(k) for k in ("messages_before_kill", "messages_readable", "readable_fraction",
                                                  "lost_s", "file", "mission_success", "restart_s")}
            if args.json:
                Path(args.json).parent.mkdir(parents=True, exist_ok=True)
                Path(args.json).write_text(json.dumps({"graph": args.graph, "seed": args.seed, "preset": args.preset,
                                                       "sets": sets, "kills": kills, "recorder": recorder}, indent=1))
    _table(kills, recorder)
    return exit_code_after_signal(0)


def _record(v: str, r: dict, kills: list[dict]) -> None:
    print(f"[chaos] {v}: restart {r.get('restart_s')} s, restored {r.get('restored') or '-'!r}, "
          f"mission {'success' if r['mission_success'] else 'FAILED: ' + str(r['mission_reason'])}"
          + (f", {r['error']}" if r.get("error") else ""), flush=True)
    kills.append({k: r.get(k) for k in ("node", "restart_s", "restored", "mission_success", "mission_reason",
                                        "kill_at_sim_s", "restarts", "wall_s", "per_node_s", "error") if k in r})


def _table(kills: list[dict], recorder: dict | None) -> None:
    print("\n| node | restart (s) | restored | mission |\n|---|---|---|---|")
    for k in kills:
        print(f"| {k['node']} | {k.get('restart_s')} | {k.get('restored') or '–'} | "
              f"{'success' if k['mission_success'] else 'failed'} |")
    if recorder:
        print(f"\nrecorder: {recorder['messages_readable']} of {recorder['messages_before_kill']} messages "
              f"readable after the kill ({recorder['readable_fraction']}); the file ends {recorder['lost_s']} s "
              f"before the kill")


if __name__ == "__main__":
    sys.exit(main())
