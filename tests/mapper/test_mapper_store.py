"""Submap cache: spawn, offload to host and disk, reload bit-identical, anchors, persistence."""
import json

import numpy as np
import pytest
import torch

from operators.mapper.gaussians import GaussianSet
from operators.mapper.geometry import invert
from operators.mapper.mapping import render_gaussians
from operators.common.camera import PinholeCamera
from operators.mapper.store import MapFormatError, SubmapStore, read_index

torch.set_num_threads(1)


def rand_set(n, d=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    return GaussianSet(torch.randn(n, 3, generator=g), torch.randn(n, generator=g) - 3, torch.randn(n, generator=g),
                       torch.rand(n, 3, generator=g), torch.randn(n, d, generator=g))


def at(x, y=0.0, z=0.0):
    T = np.eye(4)
    T[:3, 3] = [x, y, z]
    return T


def test_spawn_by_radius():
    st = SubmapStore(4, submap_radius=2.0)
    a, new = st.active(at(0), 0)
    assert new and a.id == 0
    b, new = st.active(at(1.5), 1)
    assert not new and b.id == 0
    c, new = st.active(at(2.5), 2)
    assert new and c.id == 1
    assert np.allclose(c.anchor, at(2.5))


def test_offload_and_reload_are_bit_identical(tmp_path):
    st = SubmapStore(4, submap_radius=2.0, local_radius=10.0, host_budget_bytes=0, disk_dir=tmp_path)
    ref = {}
    for i in range(3):
        s, _ = st.active(at(5.0 * i), i)
        g = rand_set(100 + i, seed=i)
        st.set_gaussians(s.id, g)
        ref[s.id] = g.clone()
    off, _ = st.update_local(at(100.0)[:3, 3])          # far away: everything leaves the device
    assert sorted(off) == [0, 1, 2]
    assert st.stats()["submaps_disk"] == 3 and st.stats()["host_bytes"] == 0
    assert (tmp_path / "index.json").is_file() and len(list((tmp_path / "submaps").glob("*.npz"))) == 3
    _, on = st.update_local(at(5.0)[:3, 3])             # anchors at 0, 5, 10 are all within 10 m
    assert sorted(on) == [0, 1, 2]
    for sid, g in ref.items():
        assert st.submaps[sid].tier == "device"
        assert st.submaps[sid].gaussians.equal(g)


def test_host_budget_evicts_least_recently_used(tmp_path):
    one = rand_set(1000).nbytes()
    st = SubmapStore(4, submap_radius=1.0, local_radius=1.0, host_budget_bytes=int(2.5 * one), disk_dir=tmp_path)
    for i in range(5):
        s, _ = st.active(at(10.0 * i), i)
        st.set_gaussians(s.id, rand_set(1000, seed=i))
        st.update_local(at(10.0 * i)[:3, 3])
    tiers = {i: s.tier for i, s in st.submaps.items()}
    assert tiers == {0: "disk", 1: "disk", 2: "host", 3: "host", 4: "device"}
    assert st.stats()["host_bytes"] <= 2.5 * one


def test_anchor_update_moves_rendered_geometry_rigidly():
    cam = PinholeCamera(40.0, 40.0, 15.5, 11.5, 32, 24)
    st = SubmapStore(3, submap_radius=2.0)
    s, _ = st.active(np.eye(4), 0)
    g = rand_set(300, d=3, seed=1)
    g.means[:, 2] = g.means[:, 2].abs() + 2.0
    g.log_sigma[:] = -3.0
    st.set_gaussians(s.id, g)
    T_wc = np.eye(4)
    before = render_gaussians(st.world_gaussians()[0], invert(T_wc), cam)
    ang = 0.3
    delta = np.eye(4)
    delta[:3, :3] = [[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]]
    delta[:3, 3] = [0.4, -0.2, 0.3]
    moved = st.apply_correction(0, delta)
    assert moved == [0]
    assert torch.equal(st.submaps[0].gaussians.means, g.means)      # Gaussians untouched
    after = render_gaussians(st.world_gaussians()[0], invert(delta @ T_wc), cam)
    for key in ("color", "depth", "silhouette", "features"):
        assert torch.allclose(before[key], after[key], atol=1e-4), key
    # from the old camera the scene now looks different
    stale = render_gaussians(st.world_gaussians()[0], invert(T_wc), cam)
    assert (stale["silhouette"] - before["silhouette"]).abs().max() > 0.1


def test_correction_only_touches_submaps_since_stamp(tmp_path):
    st = SubmapStore(4, submap_radius=1.0, disk_dir=tmp_path, host_budget_bytes=0)
    for i in range(3):
        s, _ = st.active(at(5.0 * i), 100 * i)
        st.set_gaussians(s.id, rand_set(10, seed=i))
    st.update_local(at(1000.0)[:3, 3])                  # all on disk
    delta = at(0, 1.0)
    st.apply_correction(150, delta)
    assert np.allclose(st.submaps[0].anchor, at(0)) and np.allclose(st.submaps[1].anchor, at(5))
    assert np.allclose(st.submaps[2].anchor, at(10, 1.0))
    idx = read_index(tmp_path)                           # the disk index follows
    assert np.allclose(np.array(idx["submaps"][2]["anchor"]).reshape(4, 4), at(10, 1.0))


def test_save_and_open_round_trip(tmp_path):
    st = SubmapStore(4, submap_radius=2.0, local_radius=6.0, host_budget_bytes=0, disk_dir=tmp_path / "cache")
    ref = {}
    for i in range(4):
        s, _ = st.active(at(4.0 * i), 10 * i)
        g = rand_set(50 + i, seed=10 + i)
        st.set_gaussians(s.id, g)
        st.add_keyframe(s.id, 10 * i, at(4.0 * i, 0.5))
        ref[s.id] = g.clone()
    st.update_local(at(0)[:3, 3])                        # a mix of device and disk tiers
    assert {s.tier for s in st.submaps.values()} >= {"device", "disk"}
    out = st.save(tmp_path / "map", meta={"hello": 1}, extras={"grid": np.arange(6).reshape(2, 3)})
    back = SubmapStore.open(out)
    assert back.meta == {"hello": 1} and back.next_id == 4
    assert sorted(back.submaps) == sorted(ref)
    for sid, g in ref.items():
        assert back.load(sid).equal(g)
        assert np.array_equal(back.submaps[sid].anchor, st.submaps[sid].anchor)
        assert back.submaps[sid].keyframes[0][0] == st.submaps[sid].keyframes[0][0]
        assert np.array_equal(back.submaps[sid].keyframes[0][1], st.submaps[sid].keyframes[0][1])
    new, spawned = back.active(at(40.0), 99)
    assert spawned and new.id == 4


def test_open_rejects_bad_directories(tmp_path):
    with pytest.raises(MapFormatError, match="no index.json"):
        SubmapStore.open(tmp_path)
    (tmp_path / "index.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(MapFormatError, match="not an atlas-flow-map"):
        SubmapStore.open(tmp_path)
