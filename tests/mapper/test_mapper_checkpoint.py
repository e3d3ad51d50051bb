"""A restarted mapper resumes from its checkpoint: the map of a few seconds before, not nothing.
Two mapper instances through the harness stand for the process before and after the crash (the
launcher restarts a node in the same run directory, which is where ``auto`` checkpoints live)."""
import os

import numpy as np
import torch

from atlas_flow.harness import Harness
from atlas_flow.messages import Tick
from mapper_synth import pose
from operators.mapper.operator import Mapper, checkpoint_path
from operators.mapper.store import read_index
from test_mapper_operator import SEC, frame, params

torch.set_num_threads(1)


def _map_some(h, n=3):
    for k in range(n):
        f, fm = frame(pose(-2.0, 0.0, 0.1 * k), (k + 1) * SEC)
        h.feed("rgbd", f, at_ns=(k + 1) * SEC)
        h.feed("features", fm, at_ns=(k + 1) * SEC)
        h.feed("tick", Tick(), at_ns=(k + 1) * SEC + 1)


def test_restart_resumes_from_the_checkpoint(tmp_path, monkeypatch):
    monkeypatch.setenv("ATLAS_FLOW_RUN_DIR", str(tmp_path))
    assert checkpoint_path("auto") == tmp_path / "mapper-checkpoint"
    first = Harness(Mapper, params(features="required", checkpoint_every_s=1.0))
    _map_some(first)
    before = first.take("map_stats")[-1].num_gaussians
    assert before > 0
    idx = read_index(tmp_path / "mapper-checkpoint")
    assert idx["meta"]["checkpoint_stamp"] == 3 * SEC and sum(s["count"] for s in idx["submaps"]) == before
    # the process dies without teardown (SIGKILL): nothing else is written
    second = Harness(Mapper, params(features="required", checkpoint_every_s=1.0))
    assert second.op.mapper.store.stats()["num_gaussians"] == before
    assert second.op.coverage.grid().any()                  # the explored grid came back too
    second.feed("tick", Tick(), at_ns=4 * SEC)               # the clusterer gets the restored submaps at once
    assert {s.submap_id for s in second.take("submap_summary")} == set(second.op.mapper.store.submaps)
    f, fm = frame(pose(-2.0, 0.0, 0.4), 5 * SEC)
    second.feed("rgbd", f, at_ns=5 * SEC)
    second.feed("features", fm, at_ns=5 * SEC)
    second.feed("tick", Tick(), at_ns=5 * SEC + 1)
    assert second.take("map_stats")[-1].num_gaussians >= before   # it maps on from there
    second.close()
    first.close()


def test_an_unreadable_checkpoint_is_kept_aside_and_the_mapper_starts_empty(tmp_path, monkeypatch):
    monkeypatch.setenv("ATLAS_FLOW_RUN_DIR", str(tmp_path))
    first = Harness(Mapper, params(features="required", checkpoint_every_s=1.0))
    _map_some(first, 2)
    ck = tmp_path / "mapper-checkpoint"
    sub = next((ck / "submaps").glob("*.npz"))
    data = sub.read_bytes()
    sub.write_bytes(data[: len(data) // 2])                 # cut short, as by a crash mid-write of a copy
    second = Harness(Mapper, params(features="required"))
    assert second.op.mapper.store.stats()["num_gaussians"] == 0
    aside = [p for p in os.listdir(tmp_path) if p.startswith("mapper-checkpoint.bad-")]
    assert len(aside) == 1 and (tmp_path / aside[0] / "index.json").exists()   # kept, not overwritten
    second.close()
    first.close()


def test_no_run_directory_no_checkpoint(tmp_path, monkeypatch):
    monkeypatch.delenv("ATLAS_FLOW_RUN_DIR", raising=False)
    assert checkpoint_path("auto") is None and checkpoint_path("") is None
    h = Harness(Mapper, params(features="required"))
    _map_some(h, 1)
    assert h.op.checkpoint is None
    h.close()
    assert np.all([not p.startswith("mapper-checkpoint") for p in os.listdir(tmp_path)])
