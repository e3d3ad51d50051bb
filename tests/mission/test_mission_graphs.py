"""The shipped mission graphs load and agree with themselves (the mission node scores the world
the sim runs), graphs move to ports of their own consistently, and the benchmark's bookkeeping."""
from __future__ import annotations

import importlib.util
import math

import pytest
import yaml
from mission_helpers import GRAPHS, REPO

from atlas_flow.graph import load_graph, parse_graph
from operators.mission.graphs import fresh_ports, load_mission_graph, world_overrides
from operators.sim.groundtruth import shortest_path_length, targets_for
from operators.sim.world import generate

MISSIONS = ["sim_indoor.yaml", "sim_outdoor.yaml", "sim_indoor_retask.yaml", "sim_pier.yaml", "split_robot_gpu.yaml"]


@pytest.mark.parametrize("name", MISSIONS + ["sim_pier_build.yaml"])
def test_shipped_graph_loads(name):
    spec = load_graph(GRAPHS / name)
    assert spec.clock_mode == "sim"
    sim = spec.node("sim").params
    scorer = spec.node("mission" if name != "sim_pier_build.yaml" else "teleop").params
    for k in ("world", "seed", "scale"):
        assert scorer[k] == sim[k], (name, k)


@pytest.mark.parametrize("name", MISSIONS)
def test_every_mission_task_is_reachable_in_its_world(name):
    spec = load_graph(GRAPHS / name)
    p = spec.node("mission").params
    world = generate(p["world"], p["seed"], p["scale"])
    for task in p.get("tasks", ["find cushions"]):
        assert math.isfinite(shortest_path_length(world, world.start[:2], targets_for(task))), (name, task)


def test_pier_runs_share_the_map_and_the_world():
    build, nav = load_graph(GRAPHS / "sim_pier_build.yaml"), load_graph(GRAPHS / "sim_pier.yaml")
    assert build.node("mapper").params["save_map_on_exit"] == nav.node("mapper").params["load_map"]
    assert build.node("sim").params["save_places"] == nav.node("sim").params["prior_places"]
    for k in ("world", "seed", "scale"):
        assert build.node("sim").params[k] == nav.node("sim").params[k]
    assert build.node("mapper").params["submap_radius"] == nav.node("mapper").params["submap_radius"]
    assert targets_for(build.node("teleop").params["target"]) == targets_for(nav.node("mission").params["tasks"][0])


def test_split_graph_puts_each_node_on_its_machine():
    spec = load_graph(GRAPHS / "split_robot_gpu.yaml")
    robot = {n.id for n in spec.nodes_on("robot")}
    gpu = {n.id for n in spec.nodes_on("gpu")}
    assert robot == {"sim", "driver", "local_planner", "end"}
    assert {"encoder", "mapper", "clusterer", "global_planner", "judge", "mission"} <= gpu
    assert spec.node("end").ends_graph and spec.node("mission").ends_graph


def test_fresh_ports_keeps_the_machines_meeting(tmp_path):
    text = (GRAPHS / "split_robot_gpu.yaml").read_text()
    new, mapping = fresh_ports(text)
    assert set(mapping) == {7455, 7456} and not set(mapping.values()) & {7455, 7456}
    doc = yaml.safe_load(new)
    gpu_listen = doc["machines"]["gpu"]["listen"][0]
    assert doc["machines"]["robot"]["connect"] == [gpu_listen]
    assert gpu_listen == f"tcp/127.0.0.1:{mapping[7456]}"
    parse_graph(new, str(tmp_path / "g.yaml"))
    again, _ = fresh_ports(text, mapping)
    assert again == new


def test_load_mission_graph_with_overrides_writes_what_it_runs(tmp_path):
    out = tmp_path / "g.yaml"
    spec = load_mission_graph(GRAPHS / "sim_indoor.yaml", world_overrides("indoor", 3, 0.3) + ['mission.tasks=["find a bed"]'],
                              own_ports=True, write_to=out)
    assert spec.path == str(out) and "7450" not in out.read_text()
    for n in ("sim", "mission"):
        assert (spec.node(n).params["seed"], spec.node(n).params["scale"]) == (3, 0.3)
    assert spec.node("mission").params["tasks"] == ["find a bed"]


def _eval_nav():
    spec = importlib.util.spec_from_file_location("eval_nav", REPO / "tools" / "eval_nav.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_eval_nav_bookkeeping():
    ev = _eval_nav()
    assert ev.tasks_for("indoor", None) == ["find cushions"]
    assert ev.tasks_for("outdoor", ["find cushions", "find the parking lot", "go to the bench"]) == \
        ["find the parking lot", "go to the bench"]
    rows = [dict(success=True, sp_pl=0.8, collisions=0), dict(success=False, sp_pl=0.0, collisions=2),
            dict(success=True, sp_pl=0.4, collisions=0), dict(success=True, sp_pl=1.0, collisions=0)]
    a = ev.aggregate(rows)
    assert a["success_rate"] == 0.75 and math.isclose(a["sp_pl"], 0.55) and math.isclose(a["sp_pl_successes"], 2.2 / 3)
    assert a["collisions"] == 2 and a["missions_with_collisions"] == 1 and a["missions"] is rows
    assert ev.METHODS["frontier"] == ["global_planner.semantic=false"]
    # the baseline switch exists on the planner and validates
    load_graph(GRAPHS / "sim_indoor.yaml", ev.METHODS["frontier"])
    assert ev.sets_for("outdoor", ["mission.timeout_s=600", "outdoor:sim.seed=4", "indoor:sim.seed=5"]) == \
        ["mission.timeout_s=600", "sim.seed=4"]


@pytest.mark.parametrize("name", MISSIONS + ["sim_pier_build.yaml"])
def test_mission_graphs_sense_honestly_and_the_oracle_preset_is_the_upper_bound(name):
    from operators.mission.graphs import preset_overrides

    spec = load_graph(GRAPHS / name)
    sim = spec.node("sim").params
    assert sim["drift"] is True and sim["stereo_depth"] is True and sim.get("loop_closures", True)
    assert (sim["width"], sim["height"]) == (320, 240)
    oracle = load_graph(GRAPHS / name, preset_overrides("oracle"))
    assert oracle.node("sim").params["drift"] is False and oracle.node("sim").params["stereo_depth"] is False
    assert oracle.node("encoder").params["backend"] == "sim-labels"
    with pytest.raises(ValueError, match="unknown preset"):
        preset_overrides("perfect")
