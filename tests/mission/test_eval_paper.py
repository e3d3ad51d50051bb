"""tools/eval_paper.py without running a mission: the plan (starts whose SP is in the paper's
range), the dry-run lines, and bad input (unknown id, targets not in the world, no start in
range) as one-line errors with exit 2 while the other experiments still go on."""
from __future__ import annotations

import importlib.util
import math
import re
import sys
from dataclasses import replace

import pytest
from mission_helpers import REPO


@pytest.fixture(scope="module")
def ev():
    spec = importlib.util.spec_from_file_location("eval_paper", REPO / "tools" / "eval_paper.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["eval_paper"] = mod          # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def test_the_seven_experiments_are_the_papers(ev):
    assert [e.id for e in ev.EXPERIMENTS] == ["indoor-1", "indoor-2", "outdoor-1", "outdoor-2", "outdoor-3",
                                               "outdoor-4", "outdoor-5"]
    assert ev.BY_ID["indoor-2"].tasks == ("find plants", "exit the building")
    assert ev.BY_ID["outdoor-1"].prior_map and not ev.BY_ID["outdoor-3"].prior_map
    assert ev.QUICK == ("indoor-1", "outdoor-3")
    # time limits grow with SP
    assert ev.time_limit(30.0) < ev.time_limit(180.0)


def test_dry_run_prints_one_line_per_experiment_and_seed(ev, capsys):
    code = ev.main(["--experiments", "indoor-1,outdoor-3", "--seeds", "6,7", "--dry-run"])
    out = capsys.readouterr().out.strip().splitlines()
    assert code == 0 and len(out) == 4
    rx = re.compile(r"^(indoor-1|outdoor-3) seed (6|7) '([^']+)' SP (\d+\.\d) m$")
    for line in out:
        m = rx.match(line)
        assert m, line
        sp = float(m.group(4))
        lo, hi = ev.BY_ID[m.group(1)].sp_range
        assert lo <= sp <= hi, line


def test_start_is_seeded_and_its_sp_is_the_ground_truth(ev):
    from operators.sim import groundtruth as gt

    exp = ev.BY_ID["outdoor-3"]
    a, b = ev.choose_start(exp, 6), ev.choose_start(exp, 6)
    assert a.start == b.start and a.sp_m == b.sp_m
    world = ev._world("outdoor", 6)
    region = gt.target_region(world, exp.tasks[0])
    assert math.isclose(gt.region_shortest_path(world, a.start[:2], region).length, a.sp_m, rel_tol=1e-9)
    assert world.free(a.start[0], a.start[1], 0.3)
    assert a.timeout_s == ev.time_limit(a.sp_m)


def test_bad_input_is_one_line_each_exit_2_and_the_rest_still_plans(ev, capsys):
    code = ev.main(["--experiments", "outdoor-9,outdoor-3", "--seeds", "6", "--dry-run"])
    cap = capsys.readouterr()
    assert code == 2
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and "unknown experiment 'outdoor-9'" in err[0] and "indoor-1" in err[0]
    assert cap.out.strip().splitlines()[0].startswith("outdoor-3 seed 6 'find the parking lot' SP ")


def test_targets_missing_from_the_world_and_no_start_in_range_are_named(ev):
    wrong_world = replace(ev.BY_ID["indoor-1"], id="indoor-x", tasks=("find the parking lot",))
    with pytest.raises(ev.PlanError, match=r"^indoor-x seed 6: .*none of its targets \['parking lot'\]"):
        ev.choose_start(wrong_world, 6)
    too_far = replace(ev.BY_ID["outdoor-3"], id="outdoor-far", sp_range=(900.0, 1000.0))
    with pytest.raises(ev.PlanError, match=r"^outdoor-far seed 6: no start with SP in \[900, 1000\] m"):
        ev.choose_start(too_far, 6)


def test_set_prefixes_pick_the_experiment_or_world(ev):
    exp = ev.BY_ID["outdoor-3"]
    sets = ["mapper.iterations=3", "outdoor-3:sim.seed=4", "indoor-1:sim.seed=5", "outdoor:judge.x=1", "indoor:a.b=2"]
    assert ev.sets_for(exp, sets) == ["mapper.iterations=3", "sim.seed=4", "judge.x=1"]


def test_summary_counts_failures_as_zero(ev):
    rows = [dict(method="atlas", success=True, sp_pl=0.6, collisions=0),
            dict(method="atlas", success=False, sp_pl=0.0, collisions=3),
            dict(method="frontier", success=False, sp_pl=0.0, collisions=0)]
    s = ev.summarize(rows, ["atlas", "frontier"])
    assert s["atlas"]["success_rate"] == 0.5 and math.isclose(s["atlas"]["sp_pl"], 0.3)
    assert s["atlas"]["collisions"] == 3 and s["frontier"]["sp_pl"] == 0.0


def _row(exp: str, seed: int, method: str, success: bool, sp_pl: float) -> dict:
    return dict(id=exp, task="t", world="indoor", seed=seed, method=method, success=success, pl_m=40.0, sp_m=30.0,
                sp_pl=sp_pl, map_sp_m=31.0, collisions=0, gaussians=1e5, area_m2=500.0, wall_s=200.0, sim_s=150.0,
                reason="", run_dir="r", segments=[], commit="abc1234")


def test_resume_keeps_earlier_missions_and_runs_only_the_rest(ev, tmp_path, capsys):
    import json

    results = tmp_path / "results.json"
    earlier = [_row("indoor-1", 6, "frontier", False, 0.0), _row("outdoor-3", 7, "atlas", True, 0.5),
               _row("indoor-1", 6, "atlas", True, 0.7)]
    results.write_text(json.dumps({"command": "tools/eval_paper.py --quick", "sensing": "honest",
                                   "experiments": earlier}))
    # every planned mission is already there: nothing runs, the table and summary cover all three
    code = ev.main(["--experiments", "indoor-1", "--seeds", "6", "--resume", "--json", str(results),
                    "--out", str(tmp_path / "out")])
    assert code == 0
    out = json.loads(results.read_text())
    assert [(r["id"], r["seed"], r["method"]) for r in out["experiments"]] == [
        ("indoor-1", 6, "atlas"), ("indoor-1", 6, "frontier"), ("outdoor-3", 7, "atlas")]
    assert out["commands"][0] == "tools/eval_paper.py --quick" and "--resume" in out["commands"][1]
    assert out["summary"]["atlas"]["missions_total"] == 2 and math.isclose(out["summary"]["atlas"]["sp_pl"], 0.6)
    assert out["seeds"] == [6, 7] and out["commits"] == ["abc1234"] and set(out["paper"]) == {"indoor-1", "outdoor-3"}
    assert "resuming: 3 mission(s) kept" in capsys.readouterr().out
    # other sensing cannot be mixed in
    assert ev.main(["--experiments", "indoor-1", "--seeds", "6", "--resume", "--json", str(results),
                    "--out", str(tmp_path / "out"), "--preset", "oracle"]) == 2
    assert "not oracle" in capsys.readouterr().err
