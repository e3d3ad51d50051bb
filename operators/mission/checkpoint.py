"""What the mission node must not lose when it is restarted: the task list position, the current
task's progress (start, path travelled, trajectory, shortest path), the tasks scored so far with
their verdicts, collisions, and when the mission began (sim and wall clock). Plain code, no zenoh.

The state is one JSON file in the run directory (``$ATLAS_FLOW_RUN_DIR/mission-checkpoint.json``,
shared by a node's restarts within one run, new for every run), written atomically (a temporary
file, then ``os.replace``), so a process killed while writing leaves the previous checkpoint.
Wall times are ``time.monotonic()`` values: the clock is the machine's, the same for the node's
next process. A checkpoint that cannot be read, is of another format version or belongs to
another mission (tasks, world, seed, scale) is kept aside (``.bad-<unix time>``), never
overwritten, and the node starts fresh.
"""
from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from atlas_flow.operator import state_path

from .summary import MissionRecord

VERSION = 1
FILE_NAME = "mission-checkpoint.json"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used (truncated, another version, another mission)."""


@dataclass
class MissionState:
    mission: dict                                    # the mission it belongs to (tasks, world, seed, scale)
    queue: list[str]                                 # tasks not started yet
    current: MissionRecord | None                    # the task under way
    segments: list[dict] = field(default_factory=list)   # tasks ended so far, verdicts included
    collisions: int = 0
    t0_wall: float = 0.0                             # time.monotonic() when the mission node first started
    t0_sim: int | None = None                        # graph clock at the first odometry
    done: bool = False                               # the summary was written
    gaussians: int = 0                               # the newest map statistics (for the summary)
    submaps: int = 0

    def describe(self) -> str:
        """One line for the log: what a restart got back."""
        cur = self.current
        now = (f"task {cur.task!r} under way ({cur.path_length_m:.1f} m travelled, started at sim "
               f"{cur.started_sim_ns / 1e9:.1f} s)" if cur is not None else "no task under way")
        return (f"{now}, {len(self.segments)} task(s) ended ({sum(bool(s['success']) for s in self.segments)} "
                f"succeeded), {len(self.queue)} queued, {self.collisions} collisions"
                + (", mission already done" if self.done else ""))


def checkpoint_path(setting: str) -> Path | None:
    """Where the mission node checkpoints (:func:`atlas_flow.operator.state_path`)."""
    return state_path(setting, FILE_NAME)


def _finite(v):
    """JSON has no NaN/inf: they travel as null (and come back as NaN)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite(x) for x in v]
    return v


def _nan(v) -> float:
    return math.nan if v is None else float(v)


def _xy(v) -> tuple[float, float] | None:
    return None if v is None else (float(v[0]), float(v[1]))


_SEGMENT_FLOATS = ("path_length_m", "shortest_path_m", "sp_pl", "map_sp_m", "distance_to_target_m",
                   "success_radius_m", "sim_s", "wall_s")


def encode(state: MissionState) -> bytes:
    doc = {"version": VERSION, "written_unix_s": time.time(), **asdict(state)}
    return json.dumps(_finite(doc), allow_nan=False).encode()


def decode(data: bytes, mission: dict) -> MissionState:
    """The state in ``data``; :class:`CheckpointError` when it is not a usable checkpoint of ``mission``."""
    try:
        doc = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"not JSON ({e})") from None
    if not isinstance(doc, dict) or "version" not in doc:
        raise CheckpointError("no format version")
    if doc["version"] != VERSION:
        raise CheckpointError(f"format version {doc['version']!r}, this node writes {VERSION}")
    if doc.get("mission") != mission:
        raise CheckpointError(f"another mission ({doc.get('mission')!r}, this one is {mission!r})")
    try:
        cur = doc["current"]
        rec = None
        if cur is not None:
            rec = MissionRecord(
                task=str(cur["task"]), start_xy=_xy(cur["start_xy"]), started_sim_ns=int(cur["started_sim_ns"]),  # type: ignore[arg-type]
                started_wall_s=float(cur["started_wall_s"]), path_length_m=float(cur["path_length_m"]),
                last_xy=_xy(cur["last_xy"]), shortest_path_m=_nan(cur["shortest_path_m"]),
                start_est_xy=_xy(cur["start_est_xy"]), trajectory=[_xy(p) for p in cur["trajectory"]])  # type: ignore[misc]
        segments = []
        for s in doc["segments"]:
            s = dict(s)
            for k in _SEGMENT_FLOATS:
                s[k] = _nan(s.get(k))
            s["success"] = bool(s["success"])
            s["trajectory"] = [_xy(p) for p in s.get("trajectory", [])]
            segments.append(s)
        return MissionState(mission=doc["mission"], queue=[str(t) for t in doc["queue"]], current=rec,
                            segments=segments, collisions=int(doc["collisions"]), t0_wall=float(doc["t0_wall"]),
                            t0_sim=None if doc["t0_sim"] is None else int(doc["t0_sim"]), done=bool(doc["done"]),
                            gaussians=int(doc.get("gaussians", 0)), submaps=int(doc.get("submaps", 0)))
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise CheckpointError(f"incomplete ({type(e).__name__}: {e})") from None


def save(path: Path, state: MissionState) -> None:
    """Write atomically: a reader (or the next process) sees the old file or the new one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(encode(state))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load(path: Path, mission: dict) -> tuple[MissionState | None, str]:
    """(state, "") from ``path``; (None, "") when there is none; (None, why) when it was unusable:
    then it is renamed ``<name>.bad-<unix time>`` and ``why`` names where it went."""
    if not path.exists():
        return None, ""
    try:
        return decode(path.read_bytes(), mission), ""
    except (CheckpointError, OSError) as e:
        aside = path.with_name(f"{path.name}.bad-{int(time.time())}")
        try:
            path.rename(aside)
        except OSError as e2:
            return None, f"checkpoint {path} unusable ({e}) and not movable aside ({e2})"
        return None, f"checkpoint {path} unusable ({e}); kept aside as {aside.name}"
