"""Offline: an MCAP recording -> a Rerun ``.rrd`` (``atlas-flow view FILE.mcap -o FILE.rrd``)."""
from __future__ import annotations

import fnmatch
from collections import Counter
from typing import Iterable

import msgspec

from atlas_flow.mcapio import McapReader
from atlas_flow.messages import decode, parse_attachment, resolve_type, schema_hash

from .operator import open_stream
from .rerun_log import RerunLogger


def convert_mcap(mcap_path: str, rrd_path: str, *, topics: Iterable[str] | None = None,
                 max_points: int = 20000, image_every: int = 1, spawn: bool = False,
                 application_id: str = "atlas-flow") -> dict[str, int]:
    """Log every drawable message of the recording (time = its header stamp, plus the receive
    time on a ``log_time`` timeline). Returns counts per drawn kind and of skipped messages."""
    pats = list(topics or [])
    reader = McapReader(mcap_path)
    chans = reader.channels()
    by_type = Counter(c.type_name for c in chans)
    rec, _ = open_stream(application_id, save=rrd_path, spawn=spawn)
    logger = RerunLogger(rec, max_points=max_points, image_every=image_every)
    decoders: dict[int, object] = {}
    skipped = 0
    for m in McapReader(mcap_path).records():
        rel = "/".join(m.channel.topic.split("/")[2:])
        if pats and not any(fnmatch.fnmatchcase(rel, p) or fnmatch.fnmatchcase(m.channel.topic, p) for p in pats):
            continue
        cls = decoders.get(m.channel.id)
        if cls is None:
            name, h = parse_attachment(m.channel.attachment)
            try:
                cls = resolve_type(name)
                cls = cls if schema_hash(cls) == h else False
            except LookupError:
                cls = False
            decoders[m.channel.id] = cls
        if cls is False:
            skipped += 1
            continue
        try:
            msg = decode(cls, m.data)
        except (msgspec.DecodeError, msgspec.ValidationError):
            skipped += 1
            continue
        logger.set_time(m.publish_time, m.log_time)
        # two channels of one type (two cameras): keep them apart by their node name
        node = m.channel.topic.split("/")[2] if m.channel.topic.count("/") >= 3 else None
        if not logger.log(msg, name=node if by_type[m.channel.type_name] > 1 else None):
            skipped += 1
    drawn = {"rgbd": "camera/depth (rgbd)", "features": "relevance (features)", "task": "task (task_embedding)",
             "local_map": "map (local_map)", "coverage": "top-down map (coverage)", "verdict": "verdict",
             "region_graph": "regions (region_graph)", "path": "global plan (reference_path)"}
    missing = [label for kind, label in drawn.items() if kind not in logger.counts]
    if missing:
        logger.note_missing(missing)
    rec.flush(timeout_sec=30.0)
    rec.disconnect()
    out = dict(logger.counts)
    out["skipped"] = skipped
    return out
