"""What a restarted clusterer must not lose: the newest summary of every submap it has seen.

The mapper sends a submap's summary when the submap changes or leaves the local map, never again
after that, so a clusterer process that starts mid-run would build its region graph from the
local submaps only. Each summary is therefore kept as one msgpack file in the run directory
(``$ATLAS_FLOW_RUN_DIR/clusterer-summaries/<submap id>.msgpack``, shared by a node's restarts
within one run, new for every run), written atomically (a temporary file, then ``os.replace``).
A file that cannot be read is moved aside (``.bad``) and skipped. Plain code, no zenoh.
"""
from __future__ import annotations

import os
from pathlib import Path

import msgspec

from atlas_flow.messages import decode, encode
from atlas_flow.operator import state_path
from operators.msgs import SubmapSummary

DIR_NAME = "clusterer-summaries"


def store_dir(setting: str) -> Path | None:
    """Where the clusterer keeps its summaries (:func:`atlas_flow.operator.state_path`)."""
    return state_path(setting, DIR_NAME)


def save(folder: Path, msg: SubmapSummary) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{int(msg.submap_id)}.msgpack"
    tmp = path.with_suffix(".tmp")
    tmp.write_bytes(encode(msg))
    os.replace(tmp, path)


def load(folder: Path) -> tuple[list[SubmapSummary], list[str]]:
    """The stored summaries in submap order, and one line per file that could not be read."""
    out: list[SubmapSummary] = []
    bad: list[str] = []
    if not folder.is_dir():
        return out, bad
    for path in sorted(folder.glob("*.msgpack"), key=lambda p: (len(p.stem), p.stem)):
        try:
            out.append(decode(SubmapSummary, path.read_bytes()))
        except (OSError, msgspec.DecodeError, msgspec.ValidationError) as e:
            bad.append(f"{path.name}: {e}")
            try:
                os.replace(path, path.with_suffix(".bad"))
            except OSError:
                pass
    return out, bad
