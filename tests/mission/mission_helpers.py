"""Shared set-up of the mission integration tests: real graphs, real operators, small worlds.

CI size: the graphs' indoor world at scale 0.4, a 160×120 camera, 3 mapper iterations, one torch
thread per operator, the viewer thinned out, and the ``oracle`` sensing preset (ground-truth
poses, clean depth, the simulator's labels): these tests check the pipeline — processes,
restarts, re-tasking, the split across machines, the summary — and must succeed on a loaded CI
machine; what the robot achieves with honest sensing and the learned encoder is measured by
``tools/eval_paper.py``, not asserted here. Everything else is the shipped graph. Each test
runs its graph on zenoh ports of its own (``own_ports``), so tests and other people's missions
on the same machine never meet.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

from operators.mission.graphs import preset_overrides

REPO = Path(__file__).resolve().parents[2]
GRAPHS = REPO / "graphs"

CI_SETS = [
    "sim.width=160", "sim.height=120", "sim.real_time_factor=1.0",
    "mapper.iterations=3", "encoder.threads=1",
    "mission.timeout_s=300",
] + preset_overrides("oracle")
VIEWER_SETS = ["viewer.image_every=10", "viewer.max_points=2000"]


def mission_env() -> dict[str, str]:
    from operators.common.headless import headless_offline

    env = dict(os.environ)
    headless_offline(env)
    env.pop("DISPLAY", None)
    return env


def use_mission_env(monkeypatch) -> None:
    for k, v in mission_env().items():
        if os.environ.get(k) != v:
            monkeypatch.setenv(k, v)
    monkeypatch.delenv("DISPLAY", raising=False)


def cli(*args: str, timeout: float = 60.0, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``atlas-flow ARGS`` as a separate process (as a user would type it)."""
    return subprocess.run([sys.executable, "-m", "atlas_flow.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=mission_env(), cwd=cwd or REPO)


def wait_for_line(path: Path, pattern: str, timeout: float, stop=lambda: False) -> re.Match | None:
    """First match of ``pattern`` in the (growing) file ``path`` within ``timeout`` seconds."""
    rx = re.compile(pattern)
    end = time.monotonic() + timeout
    while time.monotonic() < end and not stop():
        if path.exists():
            m = rx.search(path.read_text(errors="replace"))
            if m:
                return m
        time.sleep(0.25)
    return None


def logs_tail(run_dir: Path, n: int = 25) -> str:
    """The last lines of every node's log (for assertion messages)."""
    out = []
    for f in sorted((Path(run_dir) / "logs").glob("*.log")):
        lines = f.read_text(errors="replace").splitlines()[-n:]
        out.append(f"--- {f.name}\n" + "\n".join(lines))
    return "\n".join(out)


def recorded(path: str | Path, topics: set[str]) -> list[tuple[str, object]]:
    """(topic "node/output", decoded message) of a run's MCAP, in recorded order."""
    from atlas_flow.mcapio import McapReader
    from atlas_flow.messages import decode, resolve_type

    out = []
    for m in McapReader(path).messages():
        topic = "/".join(m.topic.split("/")[2:])
        if topic in topics:
            out.append((topic, decode(resolve_type(m.channel.type_name), m.data)))
    return out


class OdomWatch:
    """Follows ``sim/odom`` of a running graph over zenoh (as a tool): sim time and true pose."""

    def __init__(self, spec) -> None:
        import threading

        from atlas_flow.graph import endpoints_for
        from atlas_flow.messages import decode
        from atlas_flow.transport import open_session
        from operators.msgs import Odometry

        self._lock = threading.Lock()
        self.first: tuple[float, float] | None = None
        self.last: tuple[float, float] | None = None
        self.stamp_s = 0.0

        def on(sample) -> None:
            try:
                m = decode(Odometry, sample.payload.to_bytes())
            except Exception:
                return
            xy = (m.true_x if m.true_x is not None else m.x, m.true_y if m.true_y is not None else m.y)
            with self._lock:
                self.first = self.first or xy
                self.last = xy
                self.stamp_s = m.header.stamp / 1e9

        self.session = open_session(endpoints_for(spec, None, role="tool"))
        self.sub = self.session.declare_subscriber(f"atlas/{spec.name}/sim/odom", on)

    def moved(self) -> float:
        """Straight-line distance from the first pose seen to the last."""
        with self._lock:
            if self.first is None or self.last is None:
                return 0.0
            return ((self.last[0] - self.first[0]) ** 2 + (self.last[1] - self.first[1]) ** 2) ** 0.5

    def wait(self, pred, timeout: float, stop=lambda: False) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not stop():
            if pred(self):
                return True
            time.sleep(0.2)
        return False

    def close(self) -> None:
        try:
            self.sub.undeclare()
            self.session.close()
        except Exception:
            pass
