"""Offline: an MCAP recording -> a Rerun ``.rrd`` (``atlas-flow view FILE.mcap -o FILE.rrd``).

Besides what the robot saw and did, a recording of a simulated run gets one evaluation-only
series, ``plots/eval/distance_to_target``: the distance from the robot's true position to the
task's nearest target, computed here by scoring code (:class:`operators.sim.groundtruth.TargetDistance`,
the sim's declared evaluation interface) from the simulator's ground-truth world. The world is the one the sim process ran with: its
effective params in its recorded input trace (``--set`` overrides included), else its log line
beside the recording (``logs/<sim>.log``), else the recorded graph file's sim params; either way it is checked against the recorded true path, and left out
(with a one-line note) when it does not fit or is not there.
"""
from __future__ import annotations

import fnmatch
import json
import os
from collections import Counter
from typing import Any, Iterable

import msgspec

from atlas_flow.lockstep import InputTrace
from atlas_flow.mcapio import META_RUN, McapReader
from atlas_flow.messages import decode, parse_attachment, resolve_type, schema_hash

from operators.msgs import Odometry, TaskPrompt
from operators.sim.groundtruth import SIM_OPERATOR

from .operator import open_stream
from .rerun_log import RerunLogger


def convert_mcap(mcap_path: str, rrd_path: str, *, topics: Iterable[str] | None = None,
                 max_points: int = 20000, image_every: int = 1, spawn: bool = False,
                 application_id: str = "atlas-flow", notes: list[str] | None = None) -> dict[str, int]:
    """Log every drawable message of the recording (time = its header stamp, plus the receive
    time on a ``log_time`` timeline). Returns counts per drawn kind and of skipped messages;
    ``notes`` (a list) gets the one-line remarks the status panel shows."""
    pats = list(topics or [])
    reader = McapReader(mcap_path)
    chans = reader.channels()
    by_type = Counter(c.type_name for c in chans)
    rec, _ = open_stream(application_id, save=rrd_path, spawn=spawn)
    logger = RerunLogger(rec, max_points=max_points, image_every=image_every)
    decoders: dict[int, object] = {}
    skipped = 0
    true_path: list[tuple[int, int, float, float]] = []      # (stamp, log time, true x, true y)
    prompts: list[tuple[int, str]] = []                       # (stamp, task prompt)
    sim_params: dict | None = None                            # the sim's effective params (its _trace)
    scan = McapReader(mcap_path)
    for m in scan.records():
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
        if isinstance(msg, Odometry) and msg.true_x is not None and msg.true_y is not None:
            true_path.append((m.publish_time, m.log_time, msg.true_x, msg.true_y))
        elif isinstance(msg, TaskPrompt) and msg.text:
            prompts.append((m.publish_time, msg.text))
        elif isinstance(msg, InputTrace) and msg.params and msg.operator == SIM_OPERATOR:
            sim_params = json.loads(msg.params)
        # two channels of one type (two cameras): keep them apart by their node name
        node = m.channel.topic.split("/")[2] if m.channel.topic.count("/") >= 3 else None
        if not logger.log(msg, name=node if by_type[m.channel.type_name] > 1 else None):
            skipped += 1
    drawn = {"rgbd": "camera/depth (rgbd)", "features": "relevance (features)", "task": "task (task_embedding)",
             "local_map": "map (local_map)", "coverage": "top-down map (coverage)", "verdict": "verdict",
             "region_graph": "regions (region_graph)", "path": "global plan (reference_path)",
             "node_stats": "per-node CPU (*/_stats)"}
    note = _log_target_distance(logger, mcap_path, scan.metadata(META_RUN) or {}, true_path, prompts, sim_params)
    logger.note(note)
    if notes is not None:
        notes.append(note)
    missing = [label for kind, label in drawn.items() if kind not in logger.counts]
    if missing:
        logger.note_missing(missing)
    rec.flush(timeout_sec=30.0)
    rec.disconnect()
    out = dict(logger.counts)
    out["skipped"] = skipped
    return out


def _log_target_distance(logger: RerunLogger, mcap_path: str, run: dict[str, Any],
                         true_path: list[tuple[int, int, float, float]], prompts: list[tuple[int, str]],
                         sim_params: dict | None = None, every_ns: int = 250_000_000) -> str:
    """Evaluation only: log ``plots/eval/distance_to_target`` from the simulator's ground truth
    (never part of what the robot sees). Returns the one-line note for the status panel."""
    from operators.sim.groundtruth import TargetDistance, sim_world_from_graph, sim_world_from_log, sim_world_from_params

    if not true_path:
        return "distance to target: not shown (no ground-truth positions in this recording)"
    if not prompts:
        return "distance to target: not shown (no task prompt in this recording)"
    graph_text = run.get("graph_text") or ""
    world, source = None, ""
    if sim_params is not None:   # what the sim ran with, --set overrides included (its recorded trace)
        world = sim_world_from_params(sim_params)
        source = "the sim's recorded parameters"
    sim_id = _sim_node_id(graph_text)
    log_path = os.path.join(os.path.dirname(os.path.abspath(mcap_path)), "logs", f"{sim_id}.log")
    if world is None and os.path.isfile(log_path):
        with open(log_path, errors="replace") as f:
            world, source = sim_world_from_log(f.read()), f"logs/{sim_id}.log"
    if world is None and graph_text:
        world, source = sim_world_from_graph(graph_text), "the recorded graph"
    if world is None:
        return "distance to target: not shown (no simulator world in this recording or beside it)"
    gt = TargetDistance(world["kind"], world["seed"], world["scale"])
    if not gt.fits([(x, y) for _, _, x, y in true_path[:: max(1, len(true_path) // 400)]]):
        return (f"distance to target: not shown (the true path does not fit the {gt.label} world from {source}; "
                "run with --set overrides the recording does not hold?)")
    prompts.sort()
    k, last = -1, None
    for stamp, log_time, x, y in true_path:
        while k + 1 < len(prompts) and prompts[k + 1][0] <= stamp:
            k += 1
            gt.set_task(prompts[k][1])
            last = None
        if k < 0 or (last is not None and stamp - last < every_ns):
            continue
        last = stamp
        logger.set_time(stamp, log_time)
        logger.eval_distance(gt(x, y))
    if not logger.counts.get("eval_distance"):
        return "distance to target: not shown (no known target for this recording's task)"
    return f"distance to target: evaluation only (ground truth of the {gt.label} world from {source})"


def _sim_node_id(graph_text: str) -> str:
    """The id of the graph's sim node (its log file is ``logs/<id>.log``); "sim" by default."""
    from operators.sim.groundtruth import sim_node

    node = sim_node(graph_text)
    return str(node["id"]) if node is not None and node.get("id") else "sim"
