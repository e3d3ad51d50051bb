"""`atlas-flow map ...` and `atlas-flow query ...` on a small saved map."""
import argparse
import json

import cv2
import numpy as np
import pytest
import torch

from atlas_flow.harness import Harness
from atlas_flow.messages import NDArray, Tick
from mapper_synth import BOX, FEATS, pose
from operators.mapper import cli
from operators.mapper.operator import Mapper
from operators.msgs import TaskEmbedding
from test_mapper_operator import SEC, frame, params

torch.set_num_threads(1)


def run(*argv):
    ap = argparse.ArgumentParser()
    cli.register(ap.add_subparsers(dest="command", required=True))
    args = ap.parse_args([str(a) for a in argv])
    return args.func(args)


@pytest.fixture(scope="module")
def saved_map(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "map"
    rng = np.random.default_rng(1)
    comps = np.linalg.qr(rng.normal(size=(384, 24)))[0].T.astype(np.float32)      # 24×384, orthonormal rows
    box = FEATS[5] @ comps
    negs = np.stack([FEATS[0] @ comps, FEATS[1] @ comps]).astype(np.float32)
    task = TaskEmbedding(text="red box", backend="test", embedding=NDArray.of((box / np.linalg.norm(box)).astype(np.float32)),
                         negatives=NDArray.of(negs / np.linalg.norm(negs, axis=1, keepdims=True)),
                         pca_mean=NDArray.of(np.zeros(384, np.float32)), pca_components=NDArray.of(comps))
    h = Harness(Mapper, params(save_map_on_exit=str(out), submap_radius=1.0))
    h.feed("task", task)
    for i, (x, y, yaw) in enumerate([(-3.0, 2.0, -0.6), (-1.0, 0.0, 0.0), (0.5, -2.5, 0.9)]):
        f, fm = frame(pose(x, y, yaw), (i + 1) * SEC)
        h.feed("rgbd", f, at_ns=(i + 1) * SEC)
        h.feed("features", fm, at_ns=(i + 1) * SEC)
        h.feed("tick", Tick(), at_ns=(i + 1) * SEC + 1)
    h.close()
    np.save(out.parent / "box.npy", box.astype(np.float32))
    return out


def test_map_info_load_save_export(saved_map, tmp_path, capsys):
    assert run("map", "info", saved_map, "--json") == 0
    info = json.loads(capsys.readouterr().out)
    assert info["submaps"] == 3 and info["gaussians"] > 1000 and info["task"]["text"] == "red box"
    assert run("map", "load", saved_map) == 0
    assert run("map", "save", saved_map, tmp_path / "copy") == 0
    capsys.readouterr()
    assert run("map", "info", tmp_path / "copy", "--json") == 0
    assert json.loads(capsys.readouterr().out)["gaussians"] == info["gaussians"]
    assert run("map", "export", saved_map, tmp_path / "m.ply") == 0
    head = (tmp_path / "m.ply").read_bytes()[:200]
    assert head.startswith(b"ply\nformat binary_little_endian")
    assert run("map", "info", tmp_path / "nowhere") == 2


def test_query_finds_and_renders_the_box(saved_map, tmp_path, capsys):
    png = tmp_path / "view.png"
    code = run("query", "red box", "--map", saved_map, "--render", png, "--embedding", saved_map.parent / "box.npy",
               "--width", 96, "--height", 72, "--json")
    assert code == 0
    res = json.loads(capsys.readouterr().out)
    c = np.array(res["centroid"])
    centre = (BOX[0] + BOX[1]) / 2
    assert np.linalg.norm(c[:2] - centre[:2]) < 0.7, c
    img = cv2.imread(str(png))
    assert img.shape == (72, 192, 3)
    best = res["submap_scores"][str(res["submap_id"])]
    assert best == max(res["submap_scores"].values())


def test_query_without_task_space_explains(tmp_path, capsys):
    out = tmp_path / "bare"
    h = Harness(Mapper, params(save_map_on_exit=str(out)))
    f, fm = frame(pose(-2.0, 0.0, 0.0), SEC)
    h.feed("rgbd", f, at_ns=SEC)
    h.feed("tick", Tick(), at_ns=SEC + 1)
    h.close()
    assert run("query", "box", "--map", out) == 2
    assert "no task space" in capsys.readouterr().err
