"""Rare-class crops: every class of the vocabulary gets crops around its cells."""

import numpy as np

from operators.encoder.learned.crops import ALIGN, class_frames, crop_offsets

STRIDE = 4


def _labels(n: int = 40, h: int = 60, w: int = 80, seed: int = 0) -> np.ndarray:
    """Sim ids 0 (floor) everywhere; sim id 3 (a 'lamp') as a 3×3 patch in every tenth frame."""
    rng = np.random.default_rng(seed)
    lab = np.zeros((n, h, w), np.uint8)
    lab[:, h // 2 :, :] = 1
    for i in range(0, n, 10):
        y, x = rng.integers(0, h - 3), rng.integers(0, w - 3)
        lab[i, y : y + 3, x : x + 3] = 3
    return lab


def test_class_frames_lists_the_frames_holding_each_class():
    lab = _labels()
    lm = np.array([0, 1, -1, 2])  # sim id 2 is outside the vocabulary
    cf = class_frames(lab, lm, 4, min_cells=4, chunk=7)
    assert list(cf.frames[2]) == [0, 10, 20, 30]
    assert len(cf.frames[0]) == 40 and len(cf.frames[1]) == 40 and len(cf.frames[3]) == 0
    assert list(cf.present) == [0, 1, 2]


def test_rare_crops_hold_the_rare_class_and_stay_aligned():
    lab = _labels()
    lm = np.array([0, 1, -1, 2])
    cf = class_frames(lab, lm, 4)
    H, W, ch, cw = 240, 320, 96, 128
    rng = np.random.default_rng(1)

    def share_with_lamp(rare: float) -> float:
        idx, oy, ox = crop_offsets(lab, lm, cf, 600, (H, W), (ch, cw), STRIDE, rare, rng)
        assert np.all(oy % ALIGN == 0) and np.all(ox % ALIGN == 0)
        assert np.all((oy >= 0) & (oy + ch <= H) & (ox >= 0) & (ox + cw <= W))
        s = STRIDE
        return float(
            np.mean(
                [(lab[i, y // s : (y + ch) // s, x // s : (x + cw) // s] == 3).any() for i, y, x in zip(idx, oy, ox)]
            )
        )

    uniform, rare = share_with_lamp(0.0), share_with_lamp(1.0)
    # uniform crops: a tenth of the frames hold a lamp, and a crop holds it about a sixth of the time
    assert uniform < 0.1
    # around a uniformly drawn class (3 present): about a third aim at the lamp and all of those hold it
    assert 0.25 < rare < 0.45


def test_no_index_or_no_share_is_uniform():
    lab = _labels()
    lm = np.array([0, 1, -1, 2])
    a = crop_offsets(lab, lm, None, 50, (240, 320), (96, 128), STRIDE, 1.0, np.random.default_rng(3))
    b = crop_offsets(
        lab, lm, class_frames(lab, lm, 4), 50, (240, 320), (96, 128), STRIDE, 0.0, np.random.default_rng(3)
    )
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
