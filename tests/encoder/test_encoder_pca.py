"""PCA bases: streaming fit, storage, round trips, the shipped sim-labels basis, tools/fit_pca.py."""
from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from operators.encoder.pca import SIM_LABELS_PCA, PCABasis, StreamingPCA, fit, reconstruction_cosine

torch.set_num_threads(2)
ROOT = Path(__file__).resolve().parents[2]


def _fit_pca_tool():
    spec = importlib.util.spec_from_file_location("fit_pca_tool", ROOT / "tools" / "fit_pca.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["fit_pca_tool"] = mod
    spec.loader.exec_module(mod)
    return mod


def _low_rank(rng, n, D=64, r=8, noise=0.01):
    basis = np.linalg.qr(rng.standard_normal((D, r)))[0].T
    x = rng.standard_normal((n, r)) * np.linspace(3, 1, r) @ basis + 0.5 + noise * rng.standard_normal((n, D))
    return x.astype(np.float32), basis


def test_streaming_fit_recovers_the_subspace():
    rng = np.random.default_rng(0)
    x, true = _low_rank(rng, 3000)
    b = fit((x[i:i + 97] for i in range(0, len(x), 97)), n_components=12, batch_size=500)  # ragged chunks
    assert b.meta["n_samples"] == 3000                                                  # nothing dropped
    np.testing.assert_allclose(b.components @ b.components.T, np.eye(12), atol=1e-4)
    # the top 8 components span the true subspace
    overlap = np.linalg.svd(b.components[:8] @ true.T, compute_uv=False)
    assert overlap.min() > 0.99
    cos = reconstruction_cosine(b, x, dims=(4, 8, 12))
    assert cos[4] < cos[8] and cos[8] > 0.999
    with pytest.raises(ValueError, match="not enough"):
        fit([x[:5]], n_components=12)


def test_save_load_truncate(tmp_path):
    rng = np.random.default_rng(1)
    x, _ = _low_rank(rng, 400)
    s = StreamingPCA(16)
    s.add(x)
    b = s.finish({"backend": "test"})
    path = tmp_path / "b.npz"
    b.save(path)
    c = PCABasis.load(path)
    np.testing.assert_array_equal(c.components, b.components)
    assert c.backend == "test" and c.full_dim == 64 and c.dim == 16
    t = c.truncate(5)
    assert t.dim == 5 and t.compress(x).shape == (400, 5) and t.decode(t.compress(x)).shape == (400, 64)
    with pytest.raises(ValueError, match="not in 1..16"):
        c.truncate(17)
    with pytest.raises(FileNotFoundError, match="fit_pca"):
        PCABasis.load(tmp_path / "missing.npz")
    with pytest.raises(ValueError, match="64-d"):
        c.compress(np.zeros((2, 10)))


@pytest.fixture(scope="module")
def sim_backend():
    from operators.encoder.backends import make_backend
    return make_backend("sim-labels")


def test_shipped_basis(sim_backend):
    """The shipped basis: what the sim-labels backend emits (class embeddings) round-trips at
    >= 0.95 at 24-d. Phrases held out of the fit do not: MiniLM's text space is far less
    anisotropic than CLIP's image features (0.78 at 24-d, 0.98 at 256-d, see docs/encoder.md)."""
    from operators.encoder import vocabulary as V
    from operators.encoder.fitting import _split
    b = PCABasis.load(SIM_LABELS_PCA)
    assert b.backend == "sim-labels" and b.full_dim == 384 and b.dim == 256
    classes = sim_backend.class_embeddings(V.SIM_CLASSES)[:-1]
    assert reconstruction_cosine(b, classes, (24,))[24] >= 0.95
    phrases = V.vocabulary()
    _, held = _split(len(phrases), b.meta["n_heldout_phrases"] / len(phrases), b.meta["seed"])
    assert len(held) == b.meta["n_heldout_phrases"]
    cos = reconstruction_cosine(b, sim_backend.encode_text([phrases[i] for i in held]).vectors)
    assert cos[12] < cos[24] < cos[48] < cos[128] < cos[256]
    assert cos[24] >= 0.75 and cos[256] >= 0.95
    assert cos == pytest.approx({int(k): v for k, v in b.meta["reconstruction_cosine"]["heldout phrases"].items()},
                                abs=1e-4)


def test_fit_pca_vocabulary_and_plot(tmp_path, capsys):
    tool = _fit_pca_tool()
    out, png = tmp_path / "sim.npz", tmp_path / "sim.png"
    assert tool.main(["--backend", "sim-labels", "--out", str(out), "--plot", str(png),
                      "--components", "64", "--json"]) == 0
    table = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(table["heldout"]) == {"12", "24", "48"}
    assert PCABasis.load(out).dim == 64 and png.stat().st_size > 5000


def _write_mcap(path: Path, frames) -> None:
    from mcap.writer import Writer

    from atlas_flow.messages import encode, inline_schema
    from operators.msgs import RGBD
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("operators.msgs:RGBD", "jsonschema", json.dumps(inline_schema(RGBD)).encode())
        cid = w.register_channel("atlas/sim/sim/rgbd", "msgpack", sid)
        for i, msg in enumerate(frames):
            w.add_message(cid, log_time=i, publish_time=i, data=encode(msg))
        w.finish()


def test_fit_pca_from_mcap(tmp_path, capsys):
    from test_encoder_sim_labels import INDOOR, OUTDOOR, indoor_labels, outdoor_labels, rgbd
    frames = [rgbd(indoor_labels(), INDOOR, stamp=i) if i % 2 else rgbd(outdoor_labels(), OUTDOOR, stamp=i)
              for i in range(6)]
    path = tmp_path / "run.mcap"
    _write_mcap(path, frames)
    tool = _fit_pca_tool()
    out = tmp_path / "mcap.npz"
    assert tool.main(["--backend", "sim-labels", "--mcap", str(path), "--out", str(out),
                      "--components", "24", "--holdout-every", "3", "--json"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    b = PCABasis.load(out)
    assert b.meta["n_frames"] == 6 and b.meta["source"].startswith("mcap:")
    # the frames hold 29 classes: 24 components reconstruct held-out frames of them well
    assert res["heldout"]["24"] > 0.9


def test_fit_pca_from_image_folder_with_clip(tmp_path, capsys):
    import cv2
    rng = np.random.default_rng(0)
    for i in range(5):
        cv2.imwrite(str(tmp_path / f"im{i}.png"), rng.integers(0, 255, (70, 100, 3), dtype=np.uint8))
    tool = _fit_pca_tool()
    out = tmp_path / "clip.npz"
    assert tool.main(["--backend", "maskclip", "--images", str(tmp_path), "--random-init", "--size", "96x64",
                      "--components", "16", "--out", str(out), "--json"]) == 0
    b = PCABasis.load(out)
    assert b.full_dim == 512 and b.dim == 16 and b.meta["backend"] == "maskclip"
    assert b.meta["n_frames"] == 5 and b.meta["weights"] == "random-init"
    assert set(json.loads(capsys.readouterr().out.strip().splitlines()[-1])["heldout"]) == {"12"}
