"""The learned encoder's relevance calibration: measured on frames, stored in the weights, sent
with every task, and applied by the one relevance function."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from atlas_flow.messages import Header
from operators.common.relevance import TaskSpace, relevance
from operators.encoder.backends import make_backend
from operators.encoder.core import EncoderCore
from operators.encoder.learned import calibration as cal
from operators.encoder.learned import net as N
from operators.encoder.learned.train import measure_calibration

torch.set_num_threads(2)


def _unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def _calibration(rng, k=4, d=16, reach=0.5):
    refs = _unit(rng.standard_normal((k, d))).astype(np.float32)
    # learned prototypes: the oracle's direction, shrunk (mean of unit vectors spread around it)
    return cal.Calibration(tuple(f"c{i}" for i in range(k)), (reach * refs).astype(np.float32), refs,
                           np.full(k, 1000))


def test_scale_is_the_learned_over_the_oracle_reach_of_the_best_class():
    rng = np.random.default_rng(0)
    c = _calibration(rng, reach=0.5)
    for i in range(4):
        assert c.scale(c.references[i] * 3.0) == pytest.approx(0.5, abs=1e-6)   # any norm of the prompt
    assert _calibration(rng, reach=0.01).scale(c.references[0]) == cal.SCALE_RANGE[0]   # clipped
    few = cal.Calibration(c.classes, c.prototypes, c.references, np.full(4, cal.MIN_CELLS - 1))
    assert few.scale(c.references[0]) == 1.0                     # no class with enough cells: no scale


def test_measure_averages_unit_features_per_class():
    torch.manual_seed(0)
    cfg = N.NetConfig(widths=(8, 16, 24), decoder=16, decoder4=16, code_dim=6)
    net = N.DenseEncoderNet(cfg).eval()
    rng = np.random.default_rng(1)
    comps = np.linalg.qr(rng.standard_normal((20, 6)))[0].T.astype(np.float32)
    mean = (0.1 * rng.standard_normal(20)).astype(np.float32)
    n, h, w = 3, 64, 96
    data = {"rgb": rng.integers(0, 255, (n, h, w, 3), dtype=np.uint8),
            "depth": rng.integers(300, 4000, (n, h, w)).astype(np.uint16),
            "labels": rng.integers(0, 3, (n, h // 4, w // 4)).astype(np.int32)}
    label_map = np.array([0, -1, 1])                  # sim class 1 is not in the vocabulary
    refs = cal.oracle_references(_unit(rng.standard_normal((2, 20))), mean, comps)
    got = measure_calibration(net, mean, comps, data, label_map, ("a", "b"), refs, every=1, batch=2)
    with torch.inference_mode():
        z = net(N.prepare_batch(torch.from_numpy(data["rgb"]), torch.from_numpy(data["depth"].astype(np.int32)), True))
    f = torch.nn.functional.normalize(z.permute(0, 2, 3, 1) @ torch.from_numpy(comps) + torch.from_numpy(mean), dim=-1).numpy()
    lab = label_map[data["labels"]]
    for k in range(2):
        assert got.cells[k] == (lab == k).sum()
        if got.cells[k] >= cal.MIN_CELLS:
            assert np.allclose(got.prototypes[k], f[lab == k].mean(0), atol=1e-5)
    # the oracle reference is the compressed-and-decoded class vector, unit length
    assert np.allclose(np.linalg.norm(refs, axis=1), 1.0, atol=1e-5)


def test_calibrated_relevance_divides_by_the_scale():
    rng = np.random.default_rng(2)
    D, d = 32, 8
    comps = np.linalg.qr(rng.standard_normal((D, d)))[0].T.astype(np.float32)
    ts = TaskSpace(_unit(rng.standard_normal(D)).astype(np.float32), _unit(rng.standard_normal((2, D))).astype(np.float32),
                   np.zeros(D, np.float32), comps)
    scaled = TaskSpace(ts.embedding, ts.negatives, ts.mean, ts.components, scale=0.5)
    z = rng.standard_normal((10, d)).astype(np.float32)
    assert np.allclose(relevance(z, scaled, "calibrated"), 2 * relevance(z, ts, "calibrated"), atol=1e-6)
    for mode in ("cosine", "pairwise"):            # only the calibrated scale moves
        assert np.allclose(relevance(z, scaled, mode), relevance(z, ts, mode))


def _fake_weights(path, calibration=None):
    cfg = N.NetConfig()
    net = N.DenseEncoderNet(cfg)
    rng = np.random.default_rng(0)
    comps = np.linalg.qr(rng.standard_normal((384, 24)))[0].T
    N.save(path, net, np.zeros(384), comps, {}, calibration)


def test_weights_carry_the_calibration_and_bad_ones_are_named(tmp_path):
    rng = np.random.default_rng(3)
    c = _calibration(rng, k=3, d=384, reach=0.6)
    good = tmp_path / "good.npz"
    _fake_weights(good, c)
    got = N.load(good).calibration
    assert got is not None and got.classes == c.classes and np.allclose(got.prototypes, c.prototypes)
    _fake_weights(tmp_path / "none.npz")
    assert N.load(tmp_path / "none.npz").calibration is None             # older files: no calibration
    bad = tmp_path / "bad.npz"
    _fake_weights(bad, cal.Calibration(c.classes, c.prototypes[:, :100], c.references, c.cells))
    with pytest.raises(N.WeightsError, match=r"bad.npz: relevance calibration of shapes"):
        N.load(bad)
    torn = tmp_path / "torn.npz"
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files if k != "calib_cells"}
    np.savez(torn, **arrays)
    with pytest.raises(N.WeightsError, match=r"torn.npz: incomplete relevance calibration"):
        N.load(torn)


def test_the_shipped_encoder_sends_its_scale_with_the_task_and_the_oracle_sends_one():
    learned = EncoderCore.build("learned")
    assert learned.backend.calibration is not None
    msg = learned.task_message("find cushions", Header())
    assert 0.3 < msg.relevance_scale < 1.0     # the network's cosines are lower than the oracle's (run 7: 0.91)
    assert TaskSpace.from_msg(msg).scale == pytest.approx(msg.relevance_scale)
    assert make_backend("sim-labels").relevance_scale(learned.task("find cushions").embedding) == 1.0
