"""The shared relevance function (operators.common.relevance), on exact small cases."""
from __future__ import annotations

import numpy as np
import pytest

from atlas_flow.messages import NDArray, decode, encode
from operators.common.relevance import DEFAULT_MODE, MODES, TaskSpace, relevance
from operators.msgs import TaskEmbedding


def _unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def _space(rng, D=32, d=6, K=4, orthonormal=True) -> TaskSpace:
    comps = np.linalg.qr(rng.standard_normal((D, d)))[0].T if orthonormal else rng.standard_normal((d, D))
    return TaskSpace(embedding=_unit(rng.standard_normal(D)).astype(np.float32),
                     negatives=_unit(rng.standard_normal((K, D))).astype(np.float32),
                     mean=(0.3 * rng.standard_normal(D)).astype(np.float32),
                     components=comps.astype(np.float32))


def _explicit(z, ts, mode, tau):
    f = _unit(ts.decode(z))
    pos = f @ ts.embedding
    if mode == "cosine":
        return pos
    if mode == "calibrated":  # divided by the task's own score after a compress/decode round trip
        return pos / float(_unit(ts.decode(ts.compress(ts.embedding[None])))[0] @ ts.embedding)
    neg = f @ ts.negatives.T
    return np.min(np.exp(tau * pos)[:, None] / (np.exp(tau * pos)[:, None] + np.exp(tau * neg)), axis=1)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("orthonormal", [True, False])
def test_matches_explicit_decode(mode, orthonormal):
    rng = np.random.default_rng(0)
    ts = _space(rng, orthonormal=orthonormal)
    z = rng.standard_normal((50, 6)).astype(np.float32)
    np.testing.assert_allclose(relevance(z, ts, mode, 7.0), _explicit(z, ts, mode, 7.0), rtol=1e-4, atol=1e-5)


def test_shapes_dtypes_and_limits():
    rng = np.random.default_rng(1)
    ts = _space(rng)
    z = rng.standard_normal((3, 4, 6)).astype(np.float16)
    assert relevance(z, ts).shape == (3, 4)
    p = relevance(z, ts, "pairwise")
    assert ((p > 0) & (p < 1)).all()
    # a feature that decodes onto the task direction scores cosine 1, its opposite -1
    z0 = rng.standard_normal(6).astype(np.float32)
    t = _unit(ts.decode(z0)).astype(np.float32)
    on = TaskSpace(t, ts.negatives, ts.mean, ts.components)
    assert relevance(z0[None], on, "cosine")[0] == pytest.approx(1.0, abs=1e-5)
    z_neg = ts.compress(-t[None] * 2.0)            # as close to -t as the basis allows
    assert relevance(z_neg, on, "cosine")[0] < relevance(z0[None], on, "cosine")[0]
    assert DEFAULT_MODE in MODES


def test_pairwise_is_no_preference_when_task_equals_a_negative():
    rng = np.random.default_rng(2)
    ts = _space(rng)
    same = TaskSpace(ts.negatives[0], ts.negatives, ts.mean, ts.components)
    z = rng.standard_normal((20, 6)).astype(np.float32)
    assert (relevance(z, same, "pairwise") <= 0.5 + 1e-6).all()


def test_temperature_changes_scale_not_order():
    rng = np.random.default_rng(3)
    ts = _space(rng)
    z = rng.standard_normal((40, 6)).astype(np.float32)
    a, b = relevance(z, ts, "pairwise", 2.0), relevance(z, ts, "pairwise", 20.0)
    np.testing.assert_array_equal(np.argsort(a), np.argsort(b))
    assert b.std() > a.std()


def test_errors():
    rng = np.random.default_rng(4)
    ts = _space(rng)
    with pytest.raises(ValueError, match="unknown relevance mode"):
        relevance(np.zeros((1, 6)), ts, "dot")
    with pytest.raises(ValueError, match="6 components"):
        relevance(np.zeros((1, 5)), ts)
    bare = TaskSpace(ts.embedding, np.zeros((0, 32), np.float32), ts.mean, ts.components)
    with pytest.raises(ValueError, match="negatives"):
        relevance(np.zeros((1, 6)), bare, "pairwise")
    assert relevance(np.zeros((1, 6)), bare, "cosine").shape == (1,)


def test_from_message_roundtrip():
    rng = np.random.default_rng(5)
    ts = _space(rng)
    msg = TaskEmbedding(text="t", backend="b", embedding=NDArray.of(ts.embedding),
                        negatives=NDArray.of(ts.negatives), pca_mean=NDArray.of(ts.mean),
                        pca_components=NDArray.of(ts.components))
    back = TaskSpace.from_msg(decode(TaskEmbedding, encode(msg)))
    z = rng.standard_normal((5, 6)).astype(np.float32)
    np.testing.assert_allclose(relevance(z, back), relevance(z, ts), atol=1e-6)


def test_the_task_message_carries_the_vocabulary_and_names_the_tasks_classes():
    """The encoder sends its vocabulary with every task; the judge's class check reads from it the
    classes a prompt names (MiniLM, the sim-labels basis)."""
    from operators.common.relevance import nearest_class, task_classes
    from operators.encoder.core import EncoderCore
    from operators.encoder.vocabulary import SIM_CLASSES

    core = EncoderCore.build("sim-labels")
    ts = TaskSpace.from_msg(decode(TaskEmbedding, encode(core.task_message("find a chair"))))
    assert ts.vocabulary is not None and ts.vocabulary.shape == (len(SIM_CLASSES), ts.embedding.shape[0])
    named = {SIM_CLASSES[i] for i in task_classes(ts, 0.79)}
    assert "chair" in named and not named & {"wall", "floor", "counter", "door"}
    # each class's own compressed embedding is nearest to itself
    z = ts.compress(ts.vocabulary)
    assert (nearest_class(z, ts) == np.arange(len(SIM_CLASSES))).mean() > 0.9
    # a message without a vocabulary (older recordings) still decodes
    old = TaskEmbedding(text="t", embedding=NDArray.of(ts.embedding), negatives=NDArray.of(ts.negatives),
                        pca_mean=NDArray.of(ts.mean), pca_components=NDArray.of(ts.components))
    assert TaskSpace.from_msg(decode(TaskEmbedding, encode(old))).vocabulary is None
