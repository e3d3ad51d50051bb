"""The live viewer: an operator that logs whatever it is wired to into Rerun.

All inputs are optional: connect the ones the graph has. Where the data goes (any
combination): ``save`` an ``.rrd`` (default ``<run dir>/viewer.rrd``), ``spawn`` a native
viewer, ``serve`` gRPC for ``rerun --connect``, or ``connect`` to a running viewer.

Per node CPU (``plots/cpu/<node>``) comes from the ``<node>/_stats`` report every runner
publishes once a second. A graph cannot wire those private topics as inputs, so with
``node_stats`` on, the viewer listens to ``atlas/<graph>/*/_stats`` itself, like
``atlas-flow top`` does, on a side zenoh session; the reports are drawn from the viewer's own
hook thread, on its next input.
"""
from __future__ import annotations

import collections
import json
import os
import time
from typing import TYPE_CHECKING, Any

import msgspec

from atlas_flow.messages import NodeStats
from atlas_flow.operator import Operator
from operators.msgs import (RGBD, Coverage, FeatureMap, LocalMap, LocalRelevance, MissionSummary, Odometry, Path,
                            RegionGraph, SubmapSummary, TaskEmbedding, Trajectory, Verdict)

if TYPE_CHECKING:
    import rerun as rr


def default_rrd_path(graph: str) -> str:
    run_dir = os.environ.get("ATLAS_FLOW_RUN_DIR") or os.path.join(
        "runs", f"{graph or 'atlas'}-{time.strftime('%Y%m%d-%H%M%S')}")
    return os.path.join(run_dir, "viewer.rrd")


def open_stream(application_id: str, *, save: str = "", spawn: bool = False, serve: bool = False,
                port: int = 9876, connect: str = "", recording_id: str | None = None) -> tuple["rr.RecordingStream", list[str]]:
    """A recording stream with the requested sinks; returns (stream, what it sends where)."""
    import rerun as rr  # here, not at import: rerun starts threads, which a forking zygote must not inherit
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    sinks: list = []
    where: list[str] = []
    if save:
        os.makedirs(os.path.dirname(os.path.abspath(save)), exist_ok=True)
        sinks.append(rr.FileSink(save))
        where.append(f"file {save}")
    if spawn:
        rr.spawn(port=port, connect=False, recording=rec)
        connect = connect or f"rerun+http://127.0.0.1:{port}/proxy"
    if connect:
        sinks.append(rr.GrpcSink(connect))
        where.append(f"viewer {connect}")
    if serve:
        server = rr.GrpcServerSink(port=port)
        sinks.append(server)
        where.append(f"serving {server.uri}")
    if not sinks:
        raise ValueError("viewer: nothing to do — set save (a path or 'auto'), spawn, serve or connect")
    from .blueprint import mission_blueprint
    rec.set_sinks(*sinks, default_blueprint=mission_blueprint())
    return rec, where


class Viewer(Operator):
    class Params(msgspec.Struct, forbid_unknown_fields=True):
        save: str = "auto"          # .rrd path; "auto": <run dir>/viewer.rrd; "": do not save
        spawn: bool = False         # start a native Rerun viewer
        serve: bool = False         # host a gRPC server (rerun --connect rerun+http://HOST:PORT/proxy)
        connect: str = ""           # stream to a running viewer at this gRPC url
        port: int = 9876            # for spawn / serve
        max_points: int = 20000     # Gaussians drawn per map update
        image_every: int = 1        # log every n-th camera frame
        application_id: str = "atlas-flow"
        node_stats: bool = True     # plot every node's CPU from its <node>/_stats (a side subscription)

    inputs = {
        "rgbd": RGBD,
        "odom": Odometry,
        "local_map": LocalMap,
        "submaps": SubmapSummary,
        "region_graph": RegionGraph,
        "reference_path": Path,
        "trajectory": Trajectory,
        "verdict": Verdict,
        "local_relevance": LocalRelevance,
        "features": FeatureMap,
        "task": TaskEmbedding,
        "coverage": Coverage,
        "summary": MissionSummary,
    }
    outputs = {}

    def setup(self) -> None:
        p = self.params
        save = default_rrd_path(self.ctx.graph) if p.save == "auto" else p.save
        self.rec, where = open_stream(p.application_id, save=save, spawn=p.spawn, serve=p.serve,
                                      port=p.port, connect=p.connect)
        self.rrd_path = save
        from .rerun_log import RerunLogger

        self.logger = RerunLogger(self.rec, max_points=p.max_points, image_every=p.image_every)
        self.log.info("sending to %s", "; ".join(where))
        self._stats: collections.deque[NodeStats] = collections.deque(maxlen=4096)
        self._stats_session: Any = None
        self._stats_sub: Any = None
        if p.node_stats:
            self._listen_to_stats()

    def _listen_to_stats(self) -> None:
        """Subscribe to every runner's ``_stats`` with the endpoints this node was given (the
        zenoh callback only queues; drawing happens in :meth:`on_input`)."""
        node_cfg = os.environ.get("ATLAS_FLOW_NODE")
        if not node_cfg:        # not under the runner (the test harness): nothing to listen to
            return
        from atlas_flow.transport import DropCounter, Endpoints, open_session, subscribe_typed, topic_key

        try:
            ep = Endpoints.from_json(json.dumps(json.loads(node_cfg)["endpoints"]))
            ep.listen = []      # a client of the graph, like atlas-flow top: it listens nowhere
            self._stats_session = open_session(ep)
            self._stats_sub = subscribe_typed(self._stats_session, topic_key(self.ctx.graph, "*", "_stats"), NodeStats,
                                              lambda m, _s: self._stats.append(m), DropCounter("viewer-stats"))
        except Exception as e:   # the plots are a nicety: the viewer runs on without them
            self.log.warning("per node CPU plots off: cannot subscribe to */_stats: %s: %s", type(e).__name__, e)

    def _draw_stats(self) -> None:
        while self._stats:
            st = self._stats.popleft()
            self.logger.set_time(st.header.stamp or self.ctx.now())
            self.logger.node_stats(st)

    def on_input(self, name: str, msg) -> None:
        self._draw_stats()
        self.logger.set_time(msg.header.stamp or self.ctx.now())
        self.logger.log(msg)

    def teardown(self) -> None:
        for what in ("_stats_sub", "_stats_session"):
            obj = getattr(self, what, None)
            if obj is not None:
                try:
                    obj.undeclare() if what == "_stats_sub" else obj.close()
                except Exception:
                    pass
        if getattr(self, "logger", None) is not None:
            self._draw_stats()
        rec = getattr(self, "rec", None)
        if rec is not None:
            rec.flush(timeout_sec=10.0)
            rec.disconnect()   # closes the file sink (writes the .rrd footer)
