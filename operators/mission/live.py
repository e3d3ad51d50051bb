"""Live status of a running mission for the terminal: one line with sim time, real-time factor,
distance travelled, what the global planner is heading for and the last verdict.

:class:`StatusBoard` is the plain core (messages in, a line out). :func:`watch` subscribes to
the graph's topics like any other tool (it is a zenoh client, not a node of the graph) and prints
the line: rewritten in place on a terminal, a plain line every ``every_s`` seconds otherwise (logs,
CI). The topics are found by message type in the graph, so renamed nodes still show.
"""
from __future__ import annotations

import math
import sys
import threading
import time
from typing import IO, Any

from operators.msgs import Odometry, Path, TaskPrompt, Verdict

WATCHED = {"operators.msgs:Odometry": "odom", "operators.msgs:Verdict": "verdict",
           "operators.msgs:TaskPrompt": "task", "operators.msgs:Path": "plan"}


class StatusBoard:
    """What the status line says, from the messages seen so far (robot-side data only: the
    distance is the odometry's, not the ground truth's)."""

    def __init__(self, wall_start: float | None = None) -> None:
        self.wall_start = time.monotonic() if wall_start is None else wall_start
        self.sim_s = 0.0
        self.distance_m = 0.0
        self.last_xy: tuple[float, float] | None = None
        self.task = ""
        self.plan = ""
        self.verdict = ""
        self.lock = threading.Lock()

    def update(self, kind: str, msg: Any) -> None:
        with self.lock:
            stamp = getattr(getattr(msg, "header", None), "stamp", 0) or 0
            if stamp and stamp < 10**17:           # a sim clock (wall-clock stamps are epoch times)
                self.sim_s = max(self.sim_s, stamp / 1e9)
            if kind == "odom" and isinstance(msg, Odometry):
                if self.last_xy is not None:
                    self.distance_m += math.hypot(msg.x - self.last_xy[0], msg.y - self.last_xy[1])
                self.last_xy = (msg.x, msg.y)
            elif kind == "task" and isinstance(msg, TaskPrompt):
                self.task = msg.text
            elif kind == "plan" and isinstance(msg, Path):
                pts = msg.points.array()
                goal = f" → ({pts[-1][0]:.1f}, {pts[-1][1]:.1f})" if len(pts) else ""
                self.plan = f"{msg.status}{goal} utility {msg.utility:.2f}"
            elif kind == "verdict" and isinstance(msg, Verdict):
                self.verdict = f"{'DONE' if msg.done else 'not yet'} {msg.score:.2f}"

    def line(self, wall_now: float | None = None) -> str:
        with self.lock:
            wall = max((time.monotonic() if wall_now is None else wall_now) - self.wall_start, 1e-9)
            rtf = self.sim_s / wall
            parts = [f"sim {self.sim_s:6.1f} s", f"wall {wall:5.0f} s", f"RTF {rtf:4.2f}",
                     f"travelled {self.distance_m:5.1f} m"]
            if self.task:
                parts.insert(0, f"'{self.task}'")
            parts.append(f"plan {self.plan or '–'}")
            parts.append(f"verdict {self.verdict or '–'}")
            return " | ".join(parts)


def watched_topics(spec) -> dict[str, str]:
    """topic key -> kind, for every output of the graph whose type the status line reads."""
    from atlas_flow.transport import topic_key

    out: dict[str, str] = {}
    for node in spec.nodes:
        for output, type_name in node.output_types.items():
            kind = WATCHED.get(type_name)
            if kind and kind not in out.values():
                out[topic_key(spec.name, node.id, output)] = kind
    return out


def watch(spec, stop: threading.Event, *, machine: str | None = None, out: IO[str] = sys.stderr,
          every_s: float | None = None, board: StatusBoard | None = None) -> StatusBoard:
    """Print the status line until ``stop`` is set (run it in a thread)."""
    from atlas_flow.graph import endpoints_for
    from atlas_flow.transport import DropCounter, open_session, subscribe_typed

    board = board or StatusBoard()
    tty = bool(getattr(out, "isatty", lambda: False)())
    every = every_s if every_s is not None else (1.0 if tty else 10.0)
    session = open_session(endpoints_for(spec, machine, role="tool"))
    drops = DropCounter("status")
    subs = []
    types = {"odom": Odometry, "verdict": Verdict, "task": TaskPrompt, "plan": Path}
    for key, kind in watched_topics(spec).items():
        subs.append(subscribe_typed(session, key, types[kind], lambda m, _s, k=kind: board.update(k, m), drops,
                                    latched=kind == "task"))
    try:
        while not stop.wait(every):
            text = board.line()
            if tty:
                out.write("\r\x1b[2K" + text[: 200])
            else:
                out.write("[status] " + text + "\n")
            out.flush()
        if tty:
            out.write("\n")
            out.flush()
    finally:
        for s in subs:
            s.undeclare()
        session.close()
    return board
