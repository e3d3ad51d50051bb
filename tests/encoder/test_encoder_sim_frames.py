"""sim-labels on frames rendered by the simulator (operators.sim), with its real class list."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from atlas_flow.harness import Harness
from atlas_flow.messages import Header, NDArray
from operators.common.relevance import DEFAULT_MODE, TaskSpace, relevance
from operators.encoder import evaluate as E
from operators.encoder import vocabulary as V
from operators.encoder.operator import FeatureEncoder
from operators.msgs import RGBD, Intrinsics, Pose, TaskPrompt

sim_classes = pytest.importorskip("operators.sim.classes")
torch.set_num_threads(2)
CLASSES = tuple(sim_classes.CLASSES)


def test_every_sim_class_is_described():
    assert set(V.SIM_CLASSES) == set(CLASSES) - {"unknown"}
    assert all(V.canonical_class(c) == c for c in V.SIM_CLASSES)
    assert V.normalize_name("unknown") in V.UNKNOWN_NAMES


@pytest.fixture(scope="module")
def views():
    from operators.sim.geometry import camera_pose
    from operators.sim.groundtruth import view_pose
    from operators.sim.render import Renderer
    from operators.sim.world import generate
    out = []
    for kind, prompts in (("indoor", ["find cushions", "find plants", "exit the building", "find the tv",
                                      "find a bed", "find the kitchen"]),
                          ("outdoor", ["find the parking lot", "navigate to the entrance of the pier",
                                       "find white minivan", "find a bench", "find the entrance of a building"])):
        world = generate(kind, 0)
        with Renderer(world, 320, 240) as r:
            for prompt in prompts:
                targets = E.CATALOGUE[prompt][1]
                pose = view_pose(world, targets[0], 2.5)
                assert pose is not None, prompt
                R, t = camera_pose(pose[0], pose[1], pose[2], 0.8, math.radians(10), 0.15)
                labels = r.render(R, t).labels
                assert np.isin(labels, [CLASSES.index(c) for c in targets]).sum() > 200, prompt
                out.append(E.View(prompt, targets, labels, CLASSES))
    return out


def test_encoder_node_on_rendered_frames(views):
    h = Harness(FeatureEncoder, {"backend": "sim-labels"})
    for v in views:
        h.feed("task", TaskPrompt(text=v.prompt))
        h.feed("rgbd", RGBD(header=Header(stamp=1, frame_id="camera"), rgb=NDArray.of(np.zeros((240, 320, 3), np.uint8)),
                            depth=NDArray.of(np.ones((240, 320), np.float32)),
                            intrinsics=Intrinsics(fx=1, fy=1, cx=160, cy=120, width=320, height=240), pose=Pose(),
                            labels=NDArray.of(v.labels), classes=list(v.classes)))
        score = relevance(h.take("features")[-1].features.array(), TaskSpace.from_msg(h.take("task_embedding")[-1]))
        cells = v.labels[2::4, 2::4]
        means = {v.classes[c]: float(score[cells == c].mean()) for c in np.unique(cells)}
        assert max(means, key=means.get) in v.targets, (v.prompt, sorted(means.items(), key=lambda kv: -kv[1])[:3])


def test_default_mode_is_not_worse_on_rendered_frames(views):
    """The measurement behind the default (docs/encoder.md has it over 114 views)."""
    cos = E.frame_summary(views, "cosine", 10.0)
    pair = E.frame_summary(views, "pairwise", 10.0)
    assert DEFAULT_MODE == "cosine"
    assert cos["top1"] >= pair["top1"] and cos["pixel_auc"] >= pair["pixel_auc"] - 1e-3
    assert cos["top1"] == 1.0 and cos["pixel_auc"] > 0.95
