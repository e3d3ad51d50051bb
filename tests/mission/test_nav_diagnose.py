"""tools/nav_diagnose.py's bookkeeping on made-up plans and poses (its reading of a recording is
the mcap reader's and the ground truth's, tested where they live), and a run directory that is
not one."""
from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest
from mission_helpers import REPO


@pytest.fixture(scope="module")
def nd():
    spec = importlib.util.spec_from_file_location("nav_diagnose", REPO / "tools" / "nav_diagnose.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["nav_diagnose"] = mod
    spec.loader.exec_module(mod)
    return mod


class _Shapes:
    """A true target at (10, 0): distance from a point."""
    def __len__(self):
        return 1

    def distances(self, pts):
        return np.hypot(pts[:, 0] - 10.0, pts[:, 1])[:, None]


def test_plan_time_splits_targets_near_and_far_from_a_true_one_and_counts_switches(nd):
    d = nd.Diagnosis("r", False, 0.0)
    paths = [(0.0, "explore", np.array([5.0, 5.0])), (10.0, "ok", np.array([20.0, 0.0])),
             (15.0, "ok", np.array([20.5, 0.0])),        # the same target, re-planned
             (20.0, "ok", np.array([10.5, 0.0])),        # another one: a switch
             (30.0, "reached", np.array([9.0, 0.0])), (33.0, "explore", np.array([0.0, 0.0]))]
    nd._plan_time(d, paths, _Shapes(), 1.5)
    assert d.time == {"explore": 10.0, "ok-false": 10.0, "ok-true": 10.0, "reached": 3.0}
    assert d.switches == 1
    assert [round(h[3]) for h in d.held] == [10, 10]


def test_entering_the_building_and_waiting_at_its_exit(nd):
    info = {"building_m": (40.0, 20.0), "corridor_w": 2.0}
    # outside the west end (x < 0) at the corridor's y does not count as in; then 4 s at the
    # exit (x 40-43), 2 of them standing, then in
    poses = [(0.0, -2.0, 10.0, 0.0, 0.5), (1.0, -1.0, 10.0, 0.0, 0.5), (2.0, 41.0, 10.0, 0.0, 0.0),
             (4.0, 41.0, 10.0, 0.0, 0.5), (6.0, 39.0, 10.2, 0.0, 0.5), (7.0, 38.0, 10.2, 0.0, 0.5)]
    d = nd.Diagnosis("r", True, 0.5)
    nd._door(d, poses, info)
    assert d.entered_s == 6.0 and d.door_s == 4.0 and d.door_still_s == 2.0


def test_a_directory_that_is_no_run_is_skipped_with_exit_2(nd, tmp_path, capsys):
    assert nd.main([str(tmp_path)]) == 2
    assert "not a mission run directory" in capsys.readouterr().err


def test_the_judges_yes_is_described_with_where_the_robot_stood(nd):
    d = nd.Diagnosis("r", False, 0.0, final_yes=(171.0, "ok", "couch", 1.38))
    text = nd.describe(d)
    assert "the judge said yes at 171 s (plan ok), its best match couch, the robot 1.38 m" in text
    assert "judge said yes" not in nd.describe(nd.Diagnosis("r", False, 0.0))


def test_the_sightings_beyond_the_judges_range_are_described(nd):
    d = nd.Diagnosis("r", False, 0.0, sightings=5, sightings_on=3, sighted=[(12.0, 0.4), (80.0, 3.2)])
    text = nd.describe(d)
    assert "5 frames, 3 within 0.5 m of a true target" in text and "[12 s, 0.4 m] [80 s, 3.2 m]" in text
    assert "sightings" not in nd.describe(nd.Diagnosis("r", False, 0.0))
    assert nd._dist(_Shapes(), (10.0, 2.0)) == 2.0
