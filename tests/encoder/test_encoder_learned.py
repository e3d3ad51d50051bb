"""The learned encoder: shipped weights, bad weights and frames, a real tiny training run, and a
held-out rendered frame it must read well above chance."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from atlas_flow.harness import Harness
from atlas_flow.messages import Header, NDArray
from operators.encoder import vocabulary as V
from operators.encoder.backends import Frame, make_backend
from operators.encoder.backends.learned import DEFAULT_WEIGHTS
from operators.encoder.learned import net as N
from operators.encoder.learned import prompts as P
from operators.encoder.learned.dataset import TRAIN_SEEDS, check_eval_seeds, grid_labels
from operators.encoder.learned.segmetrics import Confusion, label_by_prompts
from operators.encoder.operator import FeatureEncoder
from operators.encoder.pca import SIM_LABELS_PCA, PCABasis
from operators.msgs import RGBD, Intrinsics, Pose

torch.set_num_threads(2)
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def backend():
    return make_backend("learned")


@pytest.fixture(scope="module")
def basis():
    return PCABasis.load(SIM_LABELS_PCA).truncate(24)


def _frame(h=240, w=320, seed=0):
    rng = np.random.default_rng(seed)
    return Frame(rgb=rng.integers(0, 255, (h, w, 3), dtype=np.uint8),
                 depth=rng.uniform(0.3, 6.0, (h, w)).astype(np.float32))


def test_shipped_weights_load_into_the_minilm_pca_space(backend, basis):
    assert DEFAULT_WEIGHTS.is_file() and DEFAULT_WEIGHTS.stat().st_size < 20e6
    assert backend.name == "learned" and not backend.privileged and backend.dim == 384
    assert np.array_equal(backend.components, basis.components) and np.array_equal(backend.mean, basis.mean)
    lo, hi = backend.meta["train_seeds"]
    assert TRAIN_SEEDS.start <= lo <= hi < TRAIN_SEEDS.stop
    f = _frame()
    z = backend.encode_compressed(f, basis.mean, basis.components)
    full = backend.encode_image(f).features
    assert z.shape == (60, 80, 24) and full.shape == (60, 80, 384)
    assert np.allclose(np.linalg.norm(full, axis=-1), 1.0, atol=1e-4)
    assert np.allclose(z, basis.compress(full), atol=1e-4)          # the fast route is exact
    b12 = basis.truncate(12)                                          # another basis: the general route
    assert np.allclose(backend.encode_compressed(f, b12.mean, b12.components), b12.compress(full), atol=1e-4)
    small = Frame(rgb=f.rgb[::2, ::2].copy(), depth=f.depth[::2, ::2].copy())
    assert backend.encode_compressed(small, basis.mean, basis.components).shape == (60, 80, 24)
    # task prompts are embedded exactly as sim-labels embeds them
    oracle = make_backend("sim-labels")
    t = ["find cushions", "a sofa pillow"]
    assert np.allclose(backend.encode_text(t).vectors, oracle.encode_text(t).vectors, atol=1e-6)


def _save_fake(path, full_dim=384, code_dim=24, drop=None):
    cfg = N.NetConfig(code_dim=code_dim)
    net = N.DenseEncoderNet(cfg)
    rng = np.random.default_rng(0)
    comps = np.linalg.qr(rng.standard_normal((full_dim, code_dim)))[0].T
    N.save(path, net, np.zeros(full_dim), comps, {})
    if drop:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files if k != drop}
        np.savez(path, **arrays)


def test_bad_weights_fail_at_start_up_naming_the_file(tmp_path):
    missing = tmp_path / "nope.npz"
    with pytest.raises(N.WeightsError, match="nope.npz.*expected an .npz"):
        make_backend("learned", weights=str(missing))
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"certainly not a zip file")
    with pytest.raises(N.WeightsError, match="corrupt.npz: not a readable"):
        make_backend("learned", weights=str(corrupt))
    other = tmp_path / "dim100.npz"
    _save_fake(other, full_dim=100)
    with pytest.raises(N.WeightsError, match=r"dim100.npz: weights are for 100-d.*384-d"):
        make_backend("learned", weights=str(other))
    torn = tmp_path / "torn.npz"
    _save_fake(torn, drop="w/head.weight")
    with pytest.raises(N.WeightsError, match=r"torn.npz: tensor 'head.weight' missing"):
        make_backend("learned", weights=str(torn))
    # the node fails at start-up too: no silent fall-back to sim-labels
    with pytest.raises(N.WeightsError, match="nope.npz"):
        Harness(FeatureEncoder, {"backend": "learned", "learned": {"weights": str(missing)}})


def _rgbd(rgb, depth, stamp=1):
    h, w = depth.shape
    return RGBD(header=Header(stamp=stamp, frame_id="camera"), rgb=NDArray.of(rgb), depth=NDArray.of(depth),
                intrinsics=Intrinsics(fx=277.0, fy=277.0, cx=(w - 1) / 2, cy=(h - 1) / 2, width=w, height=h),
                pose=Pose())


def test_the_node_drops_and_counts_frames_of_the_wrong_size_or_type():
    h = Harness(FeatureEncoder, {"threads": 2})                       # learned is the default
    assert h.op.core.name == "learned"
    f = _frame()
    h.feed("rgbd", _rgbd(f.rgb[:100], f.depth[:100]))                  # 320×100: other aspect
    h.feed("rgbd", _rgbd(f.rgb.astype(np.float32), f.depth))           # float rgb
    h.feed("rgbd", _rgbd(f.rgb, f.depth[:, :160].copy()))              # depth of another size
    assert h.take("features") == [] and h.op.dropped_frames == 3
    h.feed("rgbd", _rgbd(f.rgb, f.depth, stamp=7))
    (fm,) = h.take("features")
    assert fm.features.array().shape == (60, 80, 24) and fm.backend == "learned" and not fm.privileged
    assert fm.header.stamp == 7 and h.op.dropped_frames == 3
    h.close()


def test_the_learned_backend_is_the_default_everywhere():
    assert FeatureEncoder.Params().backend == "learned"
    seen = 0
    for g in sorted((REPO / "graphs").glob("*.yaml")):
        spec = yaml.safe_load(g.read_text())
        for node in spec.get("nodes", []):
            if str(node.get("operator", "")).startswith("operators.encoder") and \
                    str(node.get("operator", "")).endswith(":FeatureEncoder"):
                seen += 1
                assert (node.get("params") or {}).get("backend", "learned") == "learned", g.name
    assert seen >= 6


def test_unseen_prompts_were_never_trained_on():
    fitted = set(V.vocabulary()) | set(V.SIM_CLASSES)
    for cls in V.SIM_CLASSES:
        train = set(P.training_prompts(cls))
        assert cls in train and set(V.CLASS_DESCRIPTIONS[cls]) <= train
        assert not set(P.held_out_prompts(cls)) & train
        assert len(P.UNSEEN[cls]) >= 2 and not set(P.UNSEEN[cls]) & fitted, cls
    with pytest.raises(ValueError, match="training seeds"):
        check_eval_seeds([6, 1500])


def test_confusion_scores():
    c = Confusion(3)
    gt = np.array([0, 0, 1, 1, 2, -1])
    pr = np.array([0, 1, 1, 1, 0, 2])
    c.add(gt, pr)
    s = c.scores(["a", "b", "c"])
    # IoU: a 1/3 (tp 1, gt 2, pred 2), b 2/3, c 0 -> mIoU 1/3; recall 1/2, 1, 0
    assert np.isclose(s["miou"], 1 / 3) and np.isclose(s["macc"], 0.5) and s["pixels"] == 5
    assert np.isclose(s["fwiou"], 0.4 * (1 / 3) + 0.4 * (2 / 3))
    assert grid_labels(np.array([[1, 1, 2, 2], [1, 3, 2, 2]]), 2).tolist() == [[1, 2]]


def test_a_tiny_training_run_decreases_the_loss():
    from operators.encoder.learned.dataset import render_frames
    from operators.encoder.learned.train import TrainConfig, build_targets, train
    data = render_frames([1000, 1001], 2, scale=0.4)
    basis = PCABasis.load(SIM_LABELS_PCA).truncate(24)
    tg = build_targets(make_backend("sim-labels"), basis.mean, basis.components)
    cfg = TrainConfig(steps=40, batch=2, crop=(64, 96), lr=3e-3, log_every=10, seed=1)
    net, hist = train(data, tg, N.NetConfig(widths=(8, 16, 24), decoder=16, decoder4=16), cfg)
    assert len(hist) == 4 and hist[-1]["loss"] < 0.8 * hist[0]["loss"], hist


def test_on_held_out_frames_it_beats_chance_by_far(backend, basis):
    from operators.encoder.learned.dataset import PoseSampler, world_for
    from operators.sim.classes import CLASSES
    from operators.sim.render import Renderer
    label_map = np.array([V.SIM_CLASSES.index(c) if c in V.SIM_CLASSES else -1 for c in CLASSES])
    names = backend.encode_text(list(V.SIM_CLASSES)).vectors
    conf = Confusion(len(V.SIM_CLASSES))
    majority = Confusion(len(V.SIM_CLASSES))
    for kind in ("indoor", "outdoor"):
        world = world_for(6, kind, scale=0.4)                           # seed 6: never trained on
        sampler = PoseSampler(world, np.random.default_rng(3))
        with Renderer(world, 320, 240) as r:
            frames = [r.render(*sampler.camera()) for _ in range(3)]
        for f in frames:
            z = backend.encode_compressed(Frame(rgb=f.rgb, depth=f.depth), basis.mean, basis.components)
            pred = label_by_prompts(basis.decode(z), names, list(range(len(names))))
            gt = label_map[grid_labels(f.labels)]
            conf.add(gt, pred)
            common = np.bincount(gt[gt >= 0]).argmax()
            majority.add(gt, np.full_like(gt, common))
    s, m = conf.scores(), majority.scores()
    # chance here: the best constant guess (the most common class of each frame)
    assert s["pixel_acc"] > m["pixel_acc"] + 0.2 and s["miou"] > 0.2 and s["miou"] > 2 * m["miou"], (s, m)
