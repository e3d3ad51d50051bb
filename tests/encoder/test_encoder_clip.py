"""CLIP backends with the real ViT-B/16 architecture and random weights.

open_clip's package cannot be imported here (it imports torchvision), so the reference model
is open_clip's own ``model.py`` loaded by file with a stand-in for the one torchvision name its
module imports need (FrozenBatchNorm2d, used only by ResNet towers): the comparison below is
against open_clip's real code, not a copy.
"""
from __future__ import annotations

import importlib
import importlib.util
import json
import re
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import torch

from operators.encoder.backends import Frame, clip_dense, clip_loader, make_backend
from operators.encoder.backends.clip_model import CLIP

torch.set_num_threads(2)


@pytest.fixture(scope="module")
def open_clip_ref():
    """(open_clip.model module, ViT-B-16 config) from the installed open_clip files."""
    import transformers  # noqa: F401  (imported first: it probes for torchvision itself)
    spec = importlib.util.find_spec("open_clip")
    if spec is None:
        pytest.skip("open_clip_torch not installed")
    root = Path(list(spec.submodule_search_locations)[0])
    pkg = types.ModuleType("_open_clip_ref")
    pkg.__path__ = [str(root)]
    stand_in = {n: types.ModuleType(n) for n in ("torchvision", "torchvision.ops", "torchvision.ops.misc")}

    class FrozenBatchNorm2d(torch.nn.Module):
        def __init__(self, *a, **k):
            super().__init__()
    stand_in["torchvision.ops.misc"].FrozenBatchNorm2d = FrozenBatchNorm2d
    saved = {n: sys.modules.get(n) for n in stand_in}
    sys.modules["_open_clip_ref"] = pkg
    sys.modules.update(stand_in)
    try:
        model_mod = importlib.import_module("_open_clip_ref.model")
    finally:
        for n, m in saved.items():
            if m is None:
                sys.modules.pop(n, None)
            else:
                sys.modules[n] = m
    cfg = json.loads((root / "model_configs" / "ViT-B-16.json").read_text())
    return model_mod, cfg


@pytest.fixture(scope="module")
def ours():
    torch.manual_seed(0)
    return CLIP().eval()


@pytest.fixture(scope="module")
def weights_file(tmp_path_factory, ours):
    path = tmp_path_factory.mktemp("weights") / "vit_b16.pt"
    torch.save(ours.state_dict(), path)
    return path


def test_architecture_is_vit_b16(ours):
    v = ours.visual
    assert v.conv1.weight.shape == (768, 3, 16, 16)
    assert len(v.transformer.resblocks) == 12 and v.transformer.width == 768
    assert v.transformer.resblocks[0].attn.num_heads == 12
    assert v.proj.shape == (768, 512)
    assert ours.token_embedding.weight.shape == (49408, 512)
    assert ours.positional_embedding.shape == (77, 512)
    assert len(ours.transformer.resblocks) == 12 and ours.transformer.resblocks[0].attn.num_heads == 8
    assert ours.text_projection.shape == (512, 512)


def test_matches_open_clip_model_code(ours, open_clip_ref):
    model_mod, cfg = open_clip_ref
    ref = model_mod.CLIP(**cfg).eval()
    # same keys and shapes, both ways, strict
    ref.load_state_dict(ours.state_dict(), strict=True)
    ours.load_state_dict(ref.state_dict(), strict=True)
    img = torch.randn(1, 3, 224, 224)
    tokens = clip_loader.tokenizer()(["find cushions", "navigate to the entrance of the pier"])
    with torch.no_grad():
        torch.testing.assert_close(ours.encode_image(img), ref.encode_image(img), rtol=1e-4, atol=1e-4)
        torch.testing.assert_close(ours.encode_text(tokens), ref.encode_text(tokens), rtol=1e-4, atol=1e-4)
        # MaskCLIP on our tower == open_clip's last block with each token attending to itself only
        feats, tap = clip_dense.maskclip(ours.visual, img, tap_block=clip_dense.DINOISER_BLOCK)
        seen = {}
        blocks = ref.visual.transformer.resblocks
        h1 = blocks[-2].register_forward_hook(lambda m, i, o: seen.__setitem__("x", o))
        h2 = blocks[-3].ln_2.register_forward_hook(lambda m, i, o: seen.__setitem__("tap", o))
        ref.encode_image(img)
        h1.remove(), h2.remove()
        n = seen["x"].shape[1]
        own_only = torch.full((n, n), float("-inf")).fill_diagonal_(0.0)
        y = ref.visual.ln_post(blocks[-1](seen["x"], attn_mask=own_only))[:, 1:] @ ref.visual.proj
        torch.testing.assert_close(feats.reshape(1, n - 1, -1), y, rtol=1e-4, atol=1e-4)
        torch.testing.assert_close(tap, seen["tap"][:, 1:].transpose(1, 2).reshape(tap.shape), rtol=1e-4, atol=1e-4)
        # the same dense code runs on open_clip's own modules
        feats_ref, _ = clip_dense.maskclip(ref.visual, img, tap_block=clip_dense.DINOISER_BLOCK)
        torch.testing.assert_close(feats_ref, feats, rtol=1e-4, atol=1e-4)


def test_tokenizer_is_open_clip_bpe():
    tok = clip_loader.tokenizer()(["a photo of a cat", ""])
    assert tok.shape == (2, 77) and tok.dtype == torch.int64
    assert tok[0, 0] == 49406 and 49407 in tok[0].tolist()        # start / end of text
    assert tok[1, :2].tolist() == [49406, 49407] and tok[1, 2:].abs().sum() == 0


@pytest.fixture(scope="module")
def dinoiser():
    return make_backend("clip-dinoiser", random_init=True)


def test_dense_and_text_shapes(dinoiser):
    rgb = np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    out = dinoiser.encode_image(Frame(rgb=rgb))
    assert out.features.shape == (15, 20, 512) and out.features.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(out.features, axis=-1), 1.0, atol=1e-4)
    assert out.backend == "clip-dinoiser" and out.dim == 512 and out.stride == 16
    assert out.objectness.shape == (15, 20) and ((out.objectness > 0) & (out.objectness < 1)).all()
    text = dinoiser.encode_text(["find cushions", "object"])
    assert text.vectors.shape == (2, 512) and text.backend == "clip-dinoiser" and text.dim == 512
    np.testing.assert_allclose(np.linalg.norm(text.vectors, axis=-1), 1.0, atol=1e-5)
    # odd sizes are padded to whole patches
    odd = dinoiser.encode_image(Frame(rgb=rgb[:100, :150]))
    assert odd.features.shape == (7, 10, 512)


def test_guided_pooling_follows_correlations():
    feats = torch.randn(1, 2, 3, 8)
    corr = torch.eye(6)[None]                       # every patch correlated only with itself
    torch.testing.assert_close(guided := clip_dense.guided_pool(feats, corr, 0.2), feats, atol=1e-5, rtol=1e-5)
    ones = torch.ones(1, 6, 6)                      # all alike: every patch gets the mean
    pooled = clip_dense.guided_pool(feats, ones, 0.2)
    torch.testing.assert_close(pooled, feats.reshape(1, 6, 8).mean(1).expand(6, 8).reshape(1, 2, 3, 8))
    weak = torch.full((1, 6, 6), 0.1) + 0.9 * torch.eye(6)   # off-diagonal below γ: cut
    torch.testing.assert_close(clip_dense.guided_pool(feats, weak, 0.2), guided, atol=1e-5, rtol=1e-5)


def test_heads_checkpoint_roundtrip(tmp_path, dinoiser):
    path = tmp_path / "heads.pt"
    clip_dense.save_heads(dinoiser.heads, path)
    loaded = clip_dense.load_heads(path)
    for k, v in dinoiser.heads.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[k], v)
    # CLIP-DINOiser's own checkpoints nest the heads inside a bigger model state
    nested = tmp_path / "clip_dinoiser_full.pt"
    torch.save({"model": {f"module.{k}": v for k, v in dinoiser.heads.state_dict().items()}
                | {"module.clip_backbone.x": torch.zeros(1)}}, nested)
    assert clip_dense.load_heads(nested).obj_proj.weight.shape == (256, 768, 3, 3)


@pytest.mark.filterwarnings("ignore::DeprecationWarning")     # torch.jit.script/save
def test_state_dict_files_are_unwrapped(tmp_path):
    t = {"visual.proj": torch.randn(3, 2), "logit_scale": torch.tensor(1.0)}
    nested = tmp_path / "nested.pt"
    torch.save({"state_dict": {f"module.{k}": v for k, v in t.items()}, "epoch": 3}, nested)
    sd, jit = clip_loader.read_state_dict(nested)
    assert not jit and set(sd) == set(t)
    torch.testing.assert_close(sd["visual.proj"], t["visual.proj"])
    from safetensors.torch import save_file
    st = tmp_path / "w.safetensors"
    save_file(t, str(st))
    assert set(clip_loader.read_state_dict(st)[0]) == set(t)
    # OpenAI's checkpoints are TorchScript archives (and their models use QuickGELU)
    class Tower(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.proj = torch.nn.Parameter(torch.randn(3, 2))

        def forward(self, x):
            return x @ self.proj

    class Model(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.visual = Tower()
            self.register_buffer("input_resolution", torch.tensor(224))

        def forward(self, x):
            return self.visual(x)
    jit_path = tmp_path / "ViT-B-16.pt"
    torch.jit.script(Model()).save(str(jit_path))
    sd, jit = clip_loader.read_state_dict(jit_path)
    assert jit and set(sd) == {"visual.proj"}            # OpenAI's extra metadata keys dropped
    garbage = tmp_path / "garbage.bin"
    garbage.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a torch state_dict"):
        clip_loader.read_state_dict(garbage)


def test_weights_from_local_files(weights_file, ours):
    rgb = np.random.default_rng(1).integers(0, 255, (64, 96, 3), dtype=np.uint8)
    path = weights_file
    b = make_backend("maskclip", weights=str(path))
    assert b.loaded.implementation == "atlas-flow" and b.loaded.weights == str(path)
    assert not b.loaded.quick_gelu
    with torch.no_grad():
        expect = torch.nn.functional.normalize(clip_dense.maskclip(
            ours.visual, clip_dense.preprocess(rgb))[0], dim=-1)[0].numpy()
    np.testing.assert_allclose(b.encode_image(Frame(rgb=rgb)).features, expect, atol=1e-5)
    expect_text = torch.nn.functional.normalize(ours.encode_text(clip_loader.tokenizer()(["a bench"])), dim=-1)
    np.testing.assert_allclose(b.encode_text(["a bench"]).vectors, expect_text.detach().numpy(), atol=1e-5)


def test_missing_and_wrong_weights_are_clear(tmp_path):
    with pytest.raises(FileNotFoundError, match="clip.weights"):
        make_backend("maskclip")
    missing = tmp_path / "nope" / "ViT-B-16.bin"
    with pytest.raises(FileNotFoundError, match=re.escape(str(missing))):
        make_backend("maskclip", weights=str(missing))
    with pytest.raises(FileNotFoundError, match="clip.heads"):
        make_backend("clip-dinoiser", weights=str(missing))
    heads = tmp_path / "clip_dinoiser.pt"
    with pytest.raises(FileNotFoundError, match=re.escape(str(heads))):
        make_backend("clip-dinoiser", weights=str(missing), heads=str(heads))
    wrong = tmp_path / "vit_b32.pt"
    torch.save({"visual.conv1.weight": torch.zeros(768, 3, 32, 32)}, wrong)
    with pytest.raises(ValueError, match="not a ViT-B-16 CLIP checkpoint"):
        clip_loader.build(str(wrong))


def test_encoder_node_with_clip_dinoiser(tmp_path, dinoiser):
    from atlas_flow.harness import Harness
    from atlas_flow.messages import Header, NDArray
    from operators.encoder.fitting import fit_frames
    from operators.encoder.operator import FeatureEncoder
    from operators.msgs import RGBD, Intrinsics, Pose, TaskPrompt
    rng = np.random.default_rng(2)
    images = [rng.integers(0, 255, (64, 96, 3), dtype=np.uint8) for _ in range(3)]
    basis = fit_frames(dinoiser, [Frame(rgb=im) for im in images], n_components=24, holdout_every=0).basis
    path = tmp_path / "dinoiser_pca.npz"
    basis.save(path)
    with pytest.raises(FileNotFoundError, match="pca.path"):
        Harness(FeatureEncoder, {"backend": "clip-dinoiser", "clip": {"random_init": True}})
    h = Harness(FeatureEncoder, {"backend": "clip-dinoiser", "pca": {"path": str(path)},
                                 "clip": {"random_init": True}})
    h.feed("task", TaskPrompt(text="find the white minivan"))
    te = h.take("task_embedding")[0]
    assert te.backend == "clip-dinoiser" and not te.privileged and te.embedding.shape == [512]
    assert te.pca_components.shape == [24, 512]
    h.feed("rgbd", RGBD(header=Header(stamp=77, frame_id="zed"), rgb=NDArray.of(images[0]),
                        depth=NDArray.of(np.ones((64, 96), np.float32)),
                        intrinsics=Intrinsics(fx=1, fy=1, cx=48, cy=32, width=96, height=64), pose=Pose()))
    fm = h.take("features")[0]
    assert fm.header.stamp == 77 and fm.header.frame_id == "zed"
    assert fm.features.shape == [4, 6, 24] and fm.dim == 24 and fm.full_dim == 512 and not fm.privileged


def test_open_clip_is_preferred_when_importable(weights_file, ours, open_clip_ref, monkeypatch):
    """Where ``import open_clip`` works, the towers are open_clip's own. Stand in for the
    package with open_clip's real model code (``create_model(name, pretrained=None)``)."""
    model_mod, cfg = open_clip_ref
    made = []

    def create_model(name, pretrained=None):
        assert pretrained is None and name in ("ViT-B-16", "ViT-B-16-quickgelu")
        made.append(name)
        return model_mod.CLIP(**cfg, quick_gelu=name.endswith("quickgelu"))
    tok = clip_loader._standalone_tokenizer_module()
    monkeypatch.setattr(clip_loader, "open_clip_module",
                        lambda: types.SimpleNamespace(create_model=create_model, tokenize=tok.tokenize))
    b = make_backend("maskclip", weights=str(weights_file))
    assert b.loaded.implementation == "open_clip" and made == ["ViT-B-16"]
    assert type(b.model).__module__ == "_open_clip_ref.model"
    rgb = np.random.default_rng(3).integers(0, 255, (64, 96, 3), dtype=np.uint8)
    with torch.no_grad():
        expect = torch.nn.functional.normalize(clip_dense.maskclip(ours.visual, clip_dense.preprocess(rgb))[0],
                                               dim=-1)[0].numpy()
    np.testing.assert_allclose(b.encode_image(Frame(rgb=rgb)).features, expect, atol=1e-4)
    del b
    q = make_backend("maskclip", random_init=True, quick_gelu=True)
    assert q.loaded.implementation == "open_clip" and made[-1] == "ViT-B-16-quickgelu"
