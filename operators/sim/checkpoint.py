"""What the sim must not lose when it is restarted: sim time, the robot's pose, velocity,
distance driven and collisions, the drifting odometry's estimate, bias and places (its loop
closures), and the random streams of the odometry and the depth noise. Plain code, no zenoh.

A sim that came back at sim time 0 with the robot at its start would move the world's clock
backwards under every other node and teleport the robot: the graph stalls (the mapper never
answers frames older than the ones it mapped) and the mission's path is nonsense. With the
checkpoint, a restarted sim goes on from at most ``checkpoint_every_s`` sim seconds before the
kill, at the same place, with the same odometry error.

One JSON file in the run directory (:func:`atlas_flow.operator.state_path`), written atomically
(a temporary file, then ``os.replace``). A file that cannot be read, is of another version or
belongs to another world (kind, seed, scale) is kept aside as ``.bad-<unix time>`` and the sim
starts fresh.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from atlas_flow.operator import state_path

from .core import SimCore
from .odometry import Place

VERSION = 1
FILE_NAME = "sim-checkpoint.json"
_BASE = ("x", "y", "theta", "v", "w", "collisions", "last_hit", "_blocked", "distance")
_ODO = ("scale", "bias", "x", "y", "theta", "travelled_m", "_next_place_m", "_next_check_m", "closures",
        "relocalisations", "_relocalised_ns")


class CheckpointError(ValueError):
    """A checkpoint that cannot be used (truncated, another version, another world)."""


def checkpoint_path(setting: str) -> Path | None:
    return state_path(setting, FILE_NAME)


def capture(core: SimCore, world: dict, pace_ns: int | None) -> dict[str, Any]:
    """The state of ``core`` as JSON-able values (``world``: what it must be restored into)."""
    d: dict[str, Any] = {
        "version": VERSION, "world": world, "t_ns": core.t_ns, "next_cam": core._next_cam,
        "next_odom": core._next_odom, "cmd": list(core.cmd), "pace_ns": pace_ns,
        "base": {k: getattr(core.base, k) for k in _BASE},
        "depth_rng": core._depth_rng.bit_generator.state,
    }
    if core.odo is not None:
        o = core.odo
        d["odo"] = {k: getattr(o, k) for k in _ODO}
        d["odo"]["rng"] = o.rng.bit_generator.state
        d["odo"]["places"] = _places_json(o.places)
    return d


def restore(core: SimCore, d: dict[str, Any]) -> None:
    """Put a freshly built ``core`` back in the captured state."""
    core.t_ns, core._next_cam, core._next_odom = int(d["t_ns"]), int(d["next_cam"]), int(d["next_odom"])
    core.cmd = (float(d["cmd"][0]), float(d["cmd"][1]))
    for k in _BASE:
        setattr(core.base, k, d["base"][k])
    core._depth_rng.bit_generator.state = d["depth_rng"]
    if core.odo is not None and "odo" in d:
        o, s = core.odo, d["odo"]
        for k in _ODO:
            setattr(o, k, s.get(k, getattr(o, k)))   # keys added later default to a fresh run's
        o.rng.bit_generator.state = s["rng"]
        o.places = _places(s["places"])


def describe(d: dict[str, Any]) -> str:
    """One line for the log: what a restart got back."""
    b = d["base"]
    odo = d.get("odo")
    return (f"sim time {d['t_ns'] / 1e9:.1f} s, robot at ({b['x']:.2f}, {b['y']:.2f}) after {b['distance']:.1f} m, "
            f"{b['collisions']} collisions" + (f", {odo['closures']} loop closures" if odo else ""))


def save(path: Path, state: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    tmp.write_text(json.dumps(state))
    os.replace(tmp, path)


def load(path: Path, world: dict) -> dict[str, Any] | None:
    """The checkpoint at ``path`` (None: there is none). An unusable one is moved aside and
    :class:`CheckpointError` says why."""
    if not path.exists():
        return None
    try:
        d = json.loads(path.read_text())
        if not isinstance(d, dict) or d.get("version") != VERSION:
            raise CheckpointError(f"version {d.get('version') if isinstance(d, dict) else '?'}, expected {VERSION}")
        if d.get("world") != world:
            raise CheckpointError(f"it is of world {d.get('world')}, this sim runs {world}")
        for k in ("t_ns", "next_cam", "next_odom", "cmd", "base", "depth_rng"):
            if k not in d:
                raise CheckpointError(f"no {k!r}")
        return d
    except (OSError, ValueError, TypeError) as e:
        aside = path.with_name(path.name + f".bad-{int(time.time())}")
        os.replace(path, aside)
        why = e if isinstance(e, CheckpointError) else f"unreadable ({e})"
        raise CheckpointError(f"sim checkpoint {path}: {why}; kept as {aside.name}, starting fresh") from None


def _places_json(places: list[Place]) -> list:
    return [[p.stamp_ns, p.travelled_m, list(p.true), list(p.est)] for p in places]


def _places(rows: list) -> list[Place]:
    return [Place(int(a), float(b), tuple(c), tuple(e)) for a, b, c, e in rows]  # type: ignore[arg-type]


def save_places(path: str | Path, places: list[Place], world: dict) -> None:
    """The places a run's odometry kept (its true and estimated poses), for a later run in the same
    world to relocalise against (``Sim.prior_places``): the estimates are the frame of the map the
    run saved; the true poses only stand in for recognising a place."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps({"version": VERSION, "world": world, "places": _places_json(places)}))
    os.replace(tmp, out)


def load_places(path: str | Path, world: dict) -> list[Place]:
    """Places written by :func:`save_places`; a file of another world or version raises CheckpointError."""
    try:
        d = json.loads(Path(path).read_text())
        version, of = d.get("version"), d.get("world")
        places = _places(d["places"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        raise CheckpointError(f"{path}: cannot read places: {e}") from None
    if version != VERSION or of != world:
        raise CheckpointError(f"{path}: places of world {of} (v{version}), this sim runs {world} (v{VERSION})")
    return places
