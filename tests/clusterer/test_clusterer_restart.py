"""A restarted clusterer rebuilds its region graph from the summaries its previous process kept
in the run directory: the mapper never re-sends a summary of a submap it has offloaded."""
from atlas_flow.harness import Harness
from operators.clusterer import summaries
from operators.clusterer.operator import Clusterer

from tests.clusterer.test_clusterer_operator import PARAMS, WORLD, structure, summary


def test_a_new_process_rebuilds_the_region_graph_from_the_stored_summaries(tmp_path, monkeypatch):
    monkeypatch.setenv("ATLAS_FLOW_RUN_DIR", str(tmp_path))
    first = Harness(Clusterer, PARAMS)
    for sid, origin, seed in ((0, (0.0, 0.0), 1), (1, (3.0, 0.0), 2), (2, (30.0, 0.0), 3)):
        first.feed("submap_summary", summary(sid, origin, seed)[0], at_ns=sid * 10**9)
    first.feed("task", WORLD.task_msg(3, "find the class-3 thing"))
    before = first.take("region_graph")[-1]
    first.close()
    assert sorted(p.name for p in (tmp_path / summaries.DIR_NAME).iterdir()) == ["0.msgpack", "1.msgpack", "2.msgpack"]

    again = Harness(Clusterer, PARAMS)           # the restarted process: no summary arrives again
    assert again.take("region_graph") == []      # nothing before the (latched) task comes back
    again.feed("task", WORLD.task_msg(3, "find the class-3 thing"))
    (after,) = again.take("region_graph")
    assert [s.id for s in after.submaps] == [0, 1, 2]
    assert structure(after) == structure(before)
    assert [r.score for r in after.regions] == [r.score for r in before.regions]
    again.close()


def test_an_unreadable_summary_is_moved_aside_and_the_rest_restored(tmp_path, monkeypatch):
    monkeypatch.setenv("ATLAS_FLOW_RUN_DIR", str(tmp_path))
    folder = tmp_path / summaries.DIR_NAME
    summaries.save(folder, summary(0, (0.0, 0.0), 1)[0])
    (folder / "1.msgpack").write_bytes(b"\x93not a summary")
    h = Harness(Clusterer, PARAMS)
    h.feed("task", WORLD.task_msg(3, "find the class-3 thing"))
    (g,) = h.take("region_graph")
    assert [s.id for s in g.submaps] == [0]
    assert (folder / "1.bad").exists() and not (folder / "1.msgpack").exists()
    h.close()


def test_no_run_directory_no_store(monkeypatch):
    monkeypatch.delenv("ATLAS_FLOW_RUN_DIR", raising=False)
    assert summaries.store_dir("auto") is None and summaries.store_dir("") is None
