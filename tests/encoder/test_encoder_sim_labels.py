"""The sim-labels backend and the encoder node on simulated frames (label images laid out
like the simulator's indoor and outdoor worlds, named the way a simulator names classes)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from atlas_flow.harness import Harness
from atlas_flow.messages import Header, NDArray
from operators.common.relevance import TaskSpace, relevance
from operators.encoder import vocabulary as V
from operators.encoder.backends import Frame, make_backend
from operators.encoder.operator import FeatureEncoder
from operators.encoder.pca import SIM_LABELS_PCA, PCABasis
from operators.msgs import RGBD, Intrinsics, Pose, TaskPrompt

torch.set_num_threads(2)
H, W = 240, 320

INDOOR = ["floor", "wall", "ceiling", "door", "couch", "cushion", "chair_1", "table", "plant",
          "tv", "refrigerator", "shelf", "bed"]
OUTDOOR = ["outside/sky", "road", "pavement", "grass", "tree", "bench", "car", "white minivan",
           "parking_lot", "river/water", "pier", "boardwalk", "building", "entrance", "cone", "barrier"]


def _paint(boxes: dict[str, tuple[int, int, int, int]], classes: list[str]) -> np.ndarray:
    lab = np.zeros((H, W), np.int32)
    for name, (r0, r1, c0, c1) in boxes.items():
        lab[r0:r1, c0:c1] = classes.index(name)
    return lab


def indoor_labels() -> np.ndarray:
    return _paint({
        "floor": (160, 240, 0, 320), "wall": (40, 160, 0, 320), "ceiling": (0, 40, 0, 320),
        "door": (50, 160, 10, 50), "tv": (70, 110, 140, 200), "shelf": (50, 150, 280, 320),
        "refrigerator": (45, 165, 230, 275), "plant": (120, 175, 60, 80), "bed": (150, 200, 210, 228),
        "couch": (130, 200, 90, 200), "cushion": (130, 150, 100, 124), "table": (185, 215, 120, 180),
        "chair_1": (140, 210, 0, 40),
    }, INDOOR)


def outdoor_labels() -> np.ndarray:
    return _paint({
        "outside/sky": (0, 70, 0, 320), "building": (20, 110, 0, 100), "entrance": (70, 110, 40, 60),
        "tree": (10, 120, 105, 135), "grass": (110, 140, 0, 320), "road": (140, 180, 0, 320),
        "pavement": (180, 196, 0, 320), "parking_lot": (196, 240, 0, 160), "car": (200, 230, 10, 50),
        "white minivan": (196, 236, 70, 130), "river/water": (90, 140, 200, 320),
        "pier": (110, 140, 240, 300), "boardwalk": (180, 196, 160, 320), "bench": (120, 138, 150, 180),
        "cone": (150, 170, 200, 210), "barrier": (150, 170, 215, 235),
    }, OUTDOOR)


def rgbd(labels: np.ndarray, classes: list[str], stamp: int = 1_000, with_labels: bool = True) -> RGBD:
    return RGBD(header=Header(stamp=stamp, seq=7, frame_id="camera"),
                rgb=NDArray.of(np.zeros((H, W, 3), np.uint8)), depth=NDArray.of(np.ones((H, W), np.float32)),
                intrinsics=Intrinsics(fx=250.0, fy=250.0, cx=160.0, cy=120.0, width=W, height=H),
                pose=Pose(), labels=NDArray.of(labels) if with_labels else None, classes=classes)


@pytest.fixture(scope="module")
def encoder():
    h = Harness(FeatureEncoder, {"backend": "sim-labels", "task": "find cushions", "threads": 2})
    h.startup = h.take("task_embedding")                  # sent at start-up from the task param
    yield h
    h.close()


def majority(labels: np.ndarray, stride: int = 4) -> np.ndarray:
    """The class covering most of each stride×stride cell (ties: the lower id)."""
    from scipy.stats import mode
    h, w = labels.shape
    blocks = labels.reshape(h // stride, stride, w // stride, stride).transpose(0, 2, 1, 3)
    return mode(blocks.reshape(h // stride, w // stride, -1), axis=-1).mode


def _class_means(score: np.ndarray, labels: np.ndarray, classes: list[str]) -> dict[str, float]:
    cells = majority(labels)
    return {classes[c]: float(score[cells == c].mean()) for c in np.unique(cells)}


CASES = [
    ("find cushions", "indoor", {"cushion"}),
    ("a place to sit", "indoor", {"couch", "chair_1"}),
    ("find plants", "indoor", {"plant"}),
    ("exit the building", "indoor", {"door"}),
    ("parking lot", "outdoor", {"parking_lot"}),
    ("find the parking lot", "outdoor", {"parking_lot"}),
    ("find the white minivan", "outdoor", {"white minivan"}),
    ("navigate to the entrance of the pier", "outdoor", {"pier", "entrance"}),
]


@pytest.mark.parametrize("prompt,world,targets", CASES)
def test_relevance_ranks_the_right_class_first(encoder, prompt, world, targets):
    labels, classes = (indoor_labels(), INDOOR) if world == "indoor" else (outdoor_labels(), OUTDOOR)
    encoder.feed("task", TaskPrompt(text=prompt))
    encoder.feed("rgbd", rgbd(labels, classes))
    task = TaskSpace.from_msg(encoder.take("task_embedding")[-1])
    fmap = encoder.take("features")[-1]
    score = relevance(fmap.features.array(), task)
    means = _class_means(score, labels, classes)
    best = max(means, key=means.get)
    assert best in targets, f"{prompt!r}: {sorted(means.items(), key=lambda kv: -kv[1])[:3]}"
    # and the single most relevant cell of the map lies on the target
    assert classes[majority(labels).flat[int(np.argmax(score))]] in targets


def test_feature_map_message(encoder):
    [first] = encoder.startup
    assert first.text == "find cushions" and first.backend == "sim-labels" and first.privileged
    assert first.embedding.shape == [384] and first.negatives.shape == [4, 384]
    assert first.pca_mean.shape == [384] and first.pca_components.shape == [24, 384]
    encoder.feed("rgbd", rgbd(indoor_labels(), INDOOR, stamp=123_456_789))
    fm = encoder.take("features")[-1]
    assert fm.header.stamp == 123_456_789 and fm.header.frame_id == "camera"
    assert fm.features.shape == [60, 80, 24] and fm.features.dtype == "<f2"
    assert (fm.backend, fm.dim, fm.full_dim, fm.privileged) == ("sim-labels", 24, 384, True)
    # a frame without labels (a real camera) gives nothing, and the node keeps going
    encoder.feed("rgbd", rgbd(indoor_labels(), INDOOR, with_labels=False))
    assert encoder.take("features") == []


def test_output_stride_and_odd_sizes():
    h = Harness(FeatureEncoder, {"backend": "sim-labels", "output_stride": 8})
    h.feed("rgbd", rgbd(indoor_labels(), INDOOR))
    assert h.take("features")[0].features.shape == [30, 40, 24]
    assert h.take("task_embedding") == []                 # no task param, no prompt yet
    b = make_backend("sim-labels", output_stride=16)
    out = b.encode_image(Frame(labels=indoor_labels()[:100, :150], classes=INDOOR))
    assert out.features.shape == (7, 10, 384) and out.privileged and out.stride == 16


@pytest.fixture(scope="module")
def basis():
    return PCABasis.load(SIM_LABELS_PCA).truncate(24)


def test_compressed_fast_path_equals_full_path(basis):
    b = make_backend("sim-labels", blur_sigma=1.5, mix_cells=True)
    frame = Frame(labels=outdoor_labels(), classes=OUTDOOR)
    full = basis.compress(b.encode_image(frame).features)
    np.testing.assert_allclose(b.encode_compressed(frame, basis.mean, basis.components), full, atol=2e-5)


def test_noise_in_reduced_form_matches_full_noise(basis):
    """The cheap noise route must give features as far from the clean ones as full 384-d noise."""
    clean = make_backend("sim-labels")
    noisy = make_backend("sim-labels", noise_std=0.8, seed=3)
    frame = Frame(labels=indoor_labels(), classes=INDOOR, stamp=42)
    ref = basis.decode(clean.encode_compressed(frame, basis.mean, basis.components)).reshape(-1, 384)

    def mean_cos(z):
        f = basis.decode(z).reshape(-1, 384)
        return float(np.mean(np.sum(f * ref, 1) / np.linalg.norm(f, axis=1) / np.linalg.norm(ref, axis=1)))
    reduced = mean_cos(noisy.encode_compressed(frame, basis.mean, basis.components))
    full = mean_cos(basis.compress(noisy.encode_image(frame).features))
    assert reduced < 0.995 and abs(reduced - full) < 0.005


def test_imperfections_are_seeded_per_frame(basis):
    b = make_backend("sim-labels", noise_std=0.3, label_dropout=0.5, blur_sigma=1.0, seed=1)
    f1 = Frame(labels=outdoor_labels(), classes=OUTDOOR, stamp=10)
    f2 = Frame(labels=outdoor_labels(), classes=OUTDOOR, stamp=11)
    z = lambda f: b.encode_compressed(f, basis.mean, basis.components)  # noqa: E731
    np.testing.assert_array_equal(z(f1), z(f1))
    assert not np.allclose(z(f1), z(f2))
    # full dropout: every pixel is "unknown"
    gone = make_backend("sim-labels", label_dropout=1.0).encode_image(f1).features
    np.testing.assert_allclose(gone, np.broadcast_to(gone[0, 0], gone.shape), atol=1e-6)


def test_moderate_imperfections_keep_the_ranking():
    h = Harness(FeatureEncoder, {"backend": "sim-labels", "sim": {"blur_sigma": 1.0, "noise_std": 0.3, "seed": 5}})
    for prompt, world, targets in CASES[:2] + CASES[4:7]:
        labels, classes = (indoor_labels(), INDOOR) if world == "indoor" else (outdoor_labels(), OUTDOOR)
        h.feed("task", TaskPrompt(text=prompt))
        h.feed("rgbd", rgbd(labels, classes))
        means = _class_means(relevance(h.take("features")[-1].features.array(),
                                       TaskSpace.from_msg(h.take("task_embedding")[-1])), labels, classes)
        assert max(means, key=means.get) in targets, prompt


def test_class_names_and_descriptions():
    assert V.canonical_class("Parking_Lot_03") == "parking lot"
    assert V.canonical_class("outside/sky") == "sky" and V.canonical_class("river/water") == "river"
    assert V.canonical_class("cushions") == "cushion" and V.canonical_class("white minivan") == "minivan"
    assert V.canonical_class("chair_3") == "chair"
    assert V.describe("Vending_Machine_2") == ("vending machine",)  # unknown: the name itself
    assert V.describe("door", {"door": ("a red door",)}) == ("a red door",)
    assert len(V.vocabulary()) >= 400
    b = make_backend("sim-labels", descriptions={"widget": ["a small blue widget"]})
    np.testing.assert_allclose(b.class_embedding("widget"), b.encode_text(["a small blue widget"]).vectors[0],
                               atol=1e-6)


def test_relevance_cli_json(capsys):
    from operators.encoder.cli import main
    assert main(["relevance", "find cushions", "--backend", "sim-labels", "--json"]) == 0
    scores = json.loads(capsys.readouterr().out)
    assert set(scores) == set(V.SIM_CLASSES)
    assert max(scores, key=scores.get) == "cushion"
    assert main(["relevance", "a place to sit", "--world", "indoor", "--json"]) == 0
    indoor = json.loads(capsys.readouterr().out)
    assert set(indoor) == set(V.INDOOR_CLASSES) and max(indoor, key=indoor.get) in {"couch", "chair"}
    assert main(["relevance", "x", "--backend", "maskclip"]) == 2
