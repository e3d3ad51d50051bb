"""The viewer's Rerun layout: what a user sees without clicking.

Three columns: what the robot sees (camera, depth, relevance of the view to the task), what it
knows and plans (the 3D map coloured by relevance or by colour with regions, plans and path;
a top-down map with frontiers), and what it decided (task and status, the judge's verdict
with its evidence image, time series). Each view names the topics it is drawn from, so a
view that stays empty says what the recording lacks.

Entity paths (all under ``world`` are in the world frame, z up, metres)::

    world/camera/image/{rgb,depth,relevance}   camera images under the camera's pinhole
    world/robot/base, world/robot/path         the base's pose and the path driven so far
    world/map/gaussians                        Gaussians in their colour
    world/map/gaussians_relevance              the same Gaussians coloured by task relevance
    world/map/submaps, world/map/submap_graph  submap anchors and their adjacency
    world/regions                              region nodes, sized by extent, coloured by score
    world/plan/{reference_path,local_trajectory,local_relevance}
    map2d/{coverage,path,robot,plan}           top-down map (pixels; north up), frontiers orange
    task, status, verdict, verdict/evidence    text panels and the judge's evidence image
    plots/cpu/<node>                           per node CPU % (100 = one core), from <node>/_stats
    plots/real_time_factor, plots/relevance_in_view
    plots/distance_travelled_m                 odometry (what the robot believes)
    plots/eval/distance_to_target              EVALUATION ONLY: true distance to the task's nearest
                                               target, from the simulator's ground truth (offline
                                               conversion of a sim recording; never seen by the robot)

A recording opens at its first frame (rerun 0.46's blueprint cannot place the time cursor);
``atlas-flow view FILE --screenshot OUT.png`` moves it to the newest data first.
"""
from __future__ import annotations

import rerun.blueprint as rrb


def mission_blueprint() -> rrb.Blueprint:
    camera = "world/camera/image"
    sees = rrb.Vertical(
        rrb.Spatial2DView(name="camera (sim/rgbd)", origin=camera, contents="$origin/rgb"),
        rrb.Spatial2DView(name="depth (sim/rgbd)", origin=camera, contents="$origin/depth"),
        rrb.Spatial2DView(name="relevance to the task (encoder/features)", origin=camera,
                          contents=["$origin/rgb", "$origin/relevance"]),
    )
    map_3d = rrb.Tabs(
        rrb.Spatial3DView(name="map by relevance", origin="world",
                          contents=["+ world/**", "- world/map/gaussians", "- world/camera/image/depth",
                                    "- world/camera/image/relevance"]),
        rrb.Spatial3DView(name="map by colour", origin="world",
                          contents=["+ world/**", "- world/map/gaussians_relevance", "- world/camera/image/depth",
                                    "- world/camera/image/relevance", "- world/plan/local_relevance"]),
    )
    knows = rrb.Vertical(
        map_3d,
        rrb.Spatial2DView(name="top-down map (mapper/coverage; frontiers orange)", origin="map2d"),
        row_shares=[3, 2],
    )
    decides = rrb.Vertical(
        rrb.TextDocumentView(name="task and status", origin="status"),
        rrb.TextDocumentView(name="judge verdict (judge/verdict)", origin="verdict", contents="$origin"),
        rrb.Spatial2DView(name="verdict evidence", origin="verdict/evidence"),
        rrb.TimeSeriesView(name="CPU per node, % of a core (<node>/_stats)", origin="plots/cpu"),
        rrb.TimeSeriesView(name="real-time factor; relevance in view", origin="plots",
                           contents=["$origin/real_time_factor", "$origin/relevance_in_view"]),
        rrb.TimeSeriesView(name="distance (m); to target: evaluation only", origin="plots",
                           contents=["$origin/distance_travelled_m", "$origin/eval/**"]),
        row_shares=[3, 2, 2, 2, 2, 2],
    )
    return rrb.Blueprint(
        rrb.Horizontal(sees, knows, decides, column_shares=[1, 2, 1]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="graph_time"),
        auto_views=False,
        collapse_panels=True,
    )
