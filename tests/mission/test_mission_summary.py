import math

from operators.mission.summary import MissionRecord, Summary, format_table, sp_over_pl


def test_path_length_integrates_and_ignores_jitter():
    r = MissionRecord(task="t", start_xy=(0, 0), started_sim_ns=0, started_wall_s=0)
    for i in range(101):
        r.add_position(i * 0.05, 0.0)
    for _ in range(50):
        r.add_position(5.0 + 0.001, 0.0)  # standing still with noise adds nothing
    assert math.isclose(r.path_length_m, 5.0, rel_tol=1e-6)


def test_sp_over_pl():
    assert sp_over_pl(True, 8.0, 10.0) == 0.8
    assert sp_over_pl(False, 8.0, 10.0) == 0.0
    assert sp_over_pl(True, 10.0, 9.0) == 1.0     # capped: odometry shortcuts
    assert sp_over_pl(True, float("nan"), 9.0) == 0.0


def test_table_lists_the_numbers():
    s = Summary(task="find cushions", success=True, reason="done", path_length_m=12.3, shortest_path_m=9.1,
                sp_pl=0.74, collisions=0, wall_s=100, sim_s=80)
    t = format_table(s)
    assert "12.3 m" in t and "0.74" in t and "find cushions" in t
