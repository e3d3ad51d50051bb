"""Procedural image textures, one family per surface kind, made with numpy from a seed.

The seed also draws a family's parameters (wood grain frequency, plank and tile counts, weave
period, rug bands, grass blade mix), so worlds of other seeds show other textures.

The camera (and any feature encoder looking at it) should see surfaces with structure —
grain, weave, tiles, lane markings — not flat colours. Textures are light and mostly neutral
where a material tints them (furniture fabrics and woods come in colour variants); ground,
water and markings carry their colour in the image. All are encoded as PNG so the MJCF can
reference them as in-memory assets.
"""
from __future__ import annotations

from typing import Callable

import cv2
import numpy as np

SIZE = 128


def _noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Smooth value noise in [0, 1]: a random grid of ``cells``² upsampled bicubically."""
    grid = rng.random((cells + 3, cells + 3)).astype(np.float32)
    big = cv2.resize(grid, (size * (cells + 3) // cells,) * 2, interpolation=cv2.INTER_CUBIC)
    off = size // cells
    return np.clip(big[off:off + size, off:off + size], 0.0, 1.0)


def _fbm(rng: np.random.Generator, size: int, octaves: tuple[int, ...] = (4, 8, 16, 32)) -> np.ndarray:
    acc = np.zeros((size, size), np.float32)
    total = 0.0
    for i, cells in enumerate(octaves):
        w = 0.55 ** i
        acc += w * _noise(rng, size, cells)
        total += w
    acc /= total
    return (acc - acc.min()) / max(1e-6, float(acc.max() - acc.min()))


def _rgb(gray: np.ndarray, lo: tuple[float, float, float], hi: tuple[float, float, float]) -> np.ndarray:
    lo_a, hi_a = np.array(lo, np.float32), np.array(hi, np.float32)
    return gray[..., None] * (hi_a - lo_a) + lo_a


def _u8(img: np.ndarray) -> np.ndarray:
    return np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8)


def plaster(rng, s=SIZE):
    """Painted plaster: soft mottling, trowel streaks and fine grit, visible even head-on."""
    n = _fbm(rng, s, (4, 8, 16, 32))
    streak = cv2.resize(rng.random((s // 4, 3)).astype(np.float32), (s, s), interpolation=cv2.INTER_CUBIC)
    grit = rng.random((s, s)).astype(np.float32)
    g = 0.74 + 0.2 * n + 0.03 * streak + 0.05 * (grit > 0.9) - 0.05 * (grit < 0.08)
    return _u8(_rgb(np.clip(g, 0, 1), (0.0, 0.0, 0.0), (1.0, 0.99, 0.96)))


def wood(rng, s=SIZE):
    y = np.linspace(0, 1, s, dtype=np.float32)[:, None]
    warp = _fbm(rng, s, (2, 4, 8)) * 2.5
    rings = 0.5 + 0.5 * np.sin(2 * np.pi * (y * rng.uniform(5.0, 14.0) + warp))
    fine = _noise(rng, s, 64)
    g = 0.55 + 0.3 * rings + 0.15 * fine
    return _u8(_rgb(g, (0.30, 0.18, 0.08), (0.95, 0.80, 0.60)))


def planks(rng, s=SIZE):
    img = wood(rng, s).astype(np.float32) / 255
    board = s // int(rng.choice([3, 4, 6]))
    for r in range(0, s, board):
        img[r:r + 1] *= 0.45
        shade = 0.85 + 0.3 * rng.random()
        img[r + 1:r + board] *= shade
        cut = int(rng.integers(0, s))
        img[r:r + board, cut:cut + 1] *= 0.5
    return _u8(np.clip(img, 0, 1))


def tiles(rng, s=SIZE, n=None, grout=None):
    n = int(rng.choice([3, 4, 6])) if n is None else n
    grout = float(rng.uniform(0.45, 0.65)) if grout is None else grout
    base = 0.85 + 0.1 * _fbm(rng, s, (16, 32))
    img = np.repeat(base[..., None], 3, axis=2)
    step = s // n
    for i in range(n):
        for j in range(n):
            img[i * step:(i + 1) * step, j * step:(j + 1) * step] *= 0.9 + 0.12 * rng.random()
    img[::step] = grout
    img[:, ::step] = grout
    return _u8(img * np.array([0.96, 0.95, 0.92], np.float32))


def ceiling(rng, s=SIZE):
    dots = (rng.random((s, s)) > 0.93).astype(np.float32)
    img = 0.93 - 0.12 * dots - 0.04 * _noise(rng, s, 32)
    img[::s // 2] = 0.7
    img[:, ::s // 2] = 0.7
    return _u8(np.repeat(img[..., None], 3, axis=2))


def fabric(rng, s=SIZE):
    yy, xx = np.mgrid[0:s, 0:s]
    period = float(rng.choice([1.5, 2.0, 3.0, 4.0]))
    weave = 0.5 + 0.25 * (np.sin(xx * np.pi / period) * np.sin(yy * np.pi / period))
    blot = _fbm(rng, s, (4, 8))
    g = 0.72 + 0.18 * weave + 0.12 * blot
    return _u8(np.repeat(np.clip(g, 0, 1)[..., None], 3, axis=2))


def leaf(rng, s=SIZE):
    n = _fbm(rng, s, (8, 16, 32))
    spots = (_noise(rng, s, 24) > 0.62).astype(np.float32)
    g = 0.4 + 0.5 * n + 0.25 * spots
    return _u8(_rgb(np.clip(g, 0, 1), (0.05, 0.18, 0.04), (0.45, 0.75, 0.25)))


def bark(rng, s=SIZE):
    x = np.linspace(0, 1, s, dtype=np.float32)[None, :]
    warp = _fbm(rng, s, (2, 4, 8))
    streak = 0.5 + 0.5 * np.sin(2 * np.pi * (x * 14 + 1.5 * warp))
    g = 0.35 + 0.45 * streak * (0.7 + 0.3 * _noise(rng, s, 32))
    return _u8(_rgb(g, (0.12, 0.08, 0.05), (0.55, 0.42, 0.30)))


def screen(rng, s=SIZE):
    yy, xx = np.mgrid[0:s, 0:s].astype(np.float32) / s
    glare = np.clip(1.0 - np.abs(xx + yy - 0.8) * 3, 0, 1) * 0.25
    content = _fbm(rng, s, (2, 4)) * 0.25
    img = _rgb(content, (0.03, 0.04, 0.08), (0.2, 0.35, 0.6)) + glare[..., None]
    img[:4], img[-4:], img[:, :4], img[:, -4:] = 0.02, 0.02, 0.02, 0.02
    return _u8(img)


def metal(rng, s=SIZE):
    streak = cv2.resize(rng.random((s, 8)).astype(np.float32), (s, s), interpolation=cv2.INTER_LINEAR)
    g = 0.82 + 0.1 * streak + 0.05 * _noise(rng, s, 64)
    return _u8(np.repeat(np.clip(g, 0, 1)[..., None], 3, axis=2))


def asphalt(rng, s=SIZE):
    speck = rng.random((s, s)).astype(np.float32)
    g = 0.28 + 0.08 * _fbm(rng, s, (8, 16)) + 0.1 * (speck > 0.8) - 0.05 * (speck < 0.1)
    return _u8(_rgb(g, (0.0, 0.0, 0.0), (1.0, 1.0, 1.05)))


def road(rng, s=SIZE):
    """One square of road, across its full width: edge lines and a dashed centre line."""
    img = asphalt(rng, s).astype(np.float32) / 255
    white = np.array([0.92, 0.92, 0.9], np.float32)
    yellow = np.array([0.95, 0.8, 0.2], np.float32)
    e = max(2, s // 48)
    img[e:2 * e] = white
    img[s - 2 * e:s - e] = white
    c = s // 2
    img[c - e // 2 - 1:c + e // 2 + 1, : s // 2] = yellow
    return _u8(img)


def parking(rng, s=SIZE):
    """Asphalt with white parking-stall lines (one stall per quarter of the texture)."""
    img = asphalt(rng, s).astype(np.float32) / 255
    w = max(2, s // 64)
    for c in range(0, s, s // 4):
        img[: int(s * 0.4), c:c + w] = 0.9
        img[int(s * 0.6):, c:c + w] = 0.9
    return _u8(img)


def paving(rng, s=SIZE):
    img = tiles(rng, s, n=8, grout=0.45).astype(np.float32) / 255
    img *= np.array([0.85, 0.82, 0.78], np.float32)
    img *= (0.9 + 0.15 * _noise(rng, s, 32))[..., None]
    return _u8(np.clip(img, 0, 1))


def grass(rng, s=SIZE):
    blades = cv2.resize(rng.random((s * 2, s // 2)).astype(np.float32), (s, s), interpolation=cv2.INTER_LINEAR)
    mix = float(rng.uniform(0.3, 0.55))
    g = (0.8 - mix) * _fbm(rng, s, (4, 8, 16)) + mix * blades + 0.2
    return _u8(_rgb(np.clip(g, 0, 1), (0.10, 0.28, 0.06), (0.45, 0.72, 0.25)))


def water(rng, s=SIZE):
    yy = np.linspace(0, 1, s, dtype=np.float32)[:, None]
    ripple = 0.5 + 0.5 * np.sin(2 * np.pi * (yy * 12 + 1.2 * _fbm(rng, s, (2, 4, 8))))
    g = 0.3 + 0.5 * ripple * (0.6 + 0.4 * _noise(rng, s, 16))
    return _u8(_rgb(g, (0.05, 0.15, 0.30), (0.35, 0.55, 0.75)))


def facade(rng, s=SIZE):
    """A building wall with a grid of windows (one texture square = 2 × 2 windows)."""
    base = plaster(rng, s).astype(np.float32) / 255 * np.array([0.9, 0.85, 0.8], np.float32)
    q = s // 2
    for i in range(2):
        for j in range(2):
            y0, x0 = i * q + q // 4, j * q + q // 5
            glass = np.array([0.25, 0.35, 0.45], np.float32) * (0.8 + 0.4 * rng.random())
            base[y0:y0 + q // 2, x0:x0 + 3 * q // 5] = glass
            base[y0 + q // 4 - 1:y0 + q // 4 + 1, x0:x0 + 3 * q // 5] = 0.8
    return _u8(base)


def glass_door(rng, s=SIZE):
    img = np.empty((s, s, 3), np.float32)
    img[:] = (0.55, 0.6, 0.65)
    f = s // 10
    img[f:-f, f:s // 2 - f // 2] = (0.2, 0.3, 0.4)
    img[f:-f, s // 2 + f // 2:-f] = (0.2, 0.3, 0.4)
    img[s // 2 - 2:s // 2 + 2, s // 2 - 3 * f // 2:s // 2 - f // 2] = 0.9
    return _u8(img)


def stripes(rng, s=SIZE, a=(0.95, 0.45, 0.05), b=(0.95, 0.95, 0.95), n=4):
    yy, xx = np.mgrid[0:s, 0:s]
    band = ((xx + yy) // (s // n)) % 2 == 0
    img = np.where(band[..., None], np.array(a, np.float32), np.array(b, np.float32))
    return _u8(img * (0.9 + 0.1 * _noise(rng, s, 16))[..., None])


def hazard(rng, s=SIZE):
    return stripes(rng, s, (0.85, 0.1, 0.08), (0.95, 0.95, 0.95), 4)


def cone(rng, s=SIZE):
    img = np.empty((s, s, 3), np.float32)
    img[:] = (0.97, 0.45, 0.05)
    img[s // 3: s // 2] = 0.95
    return _u8(img * (0.9 + 0.1 * _noise(rng, s, 16))[..., None])


def paint(rng, s=SIZE):
    g = 0.9 + 0.08 * _fbm(rng, s, (2, 4))
    return _u8(np.repeat(g[..., None], 3, axis=2))


def rug(rng, s=SIZE):
    yy, xx = np.mgrid[0:s, 0:s].astype(np.float32) / s
    d = np.maximum(np.abs(xx - 0.5), np.abs(yy - 0.5))
    bands = 0.6 + 0.3 * (np.floor(d * int(rng.integers(6, 15))) % 2)
    return _u8(np.repeat((bands * (0.85 + 0.15 * _noise(rng, s, 32)))[..., None], 3, axis=2))


def granite(rng, s=SIZE):
    speck = rng.random((s, s)).astype(np.float32)
    g = 0.5 + 0.2 * _fbm(rng, s, (16, 32)) + 0.25 * (speck > 0.85) - 0.2 * (speck < 0.08)
    return _u8(np.repeat(np.clip(g, 0, 1)[..., None], 3, axis=2))


def slats(rng, s=SIZE):
    img = wood(rng, s).astype(np.float32) / 255
    for c in range(0, s, s // 8):
        img[:, c:c + max(2, s // 40)] *= 0.3
    return _u8(img)


GENERATORS: dict[str, Callable[[np.random.Generator], np.ndarray]] = {
    "plaster": plaster, "wood": wood, "planks": planks, "tiles": tiles, "ceiling": ceiling,
    "fabric": fabric, "leaf": leaf, "bark": bark, "screen": screen, "metal": metal,
    "asphalt": asphalt, "road": road, "parking": parking, "paving": paving, "grass": grass,
    "water": water, "facade": facade, "glass_door": glass_door, "hazard": hazard, "cone": cone,
    "paint": paint, "rug": rug, "granite": granite, "slats": slats,
}


def make_texture(kind: str, seed: int) -> np.ndarray:
    """The ``kind`` texture (H×W×3 uint8, RGB) made from ``seed``."""
    if kind not in GENERATORS:
        raise KeyError(f"unknown texture {kind!r}; known: {sorted(GENERATORS)}")
    # Each kind gets its own stream, so adding a kind never changes the others.
    kind_salt = sum((i + 1) * ord(c) for i, c in enumerate(kind))
    return GENERATORS[kind](np.random.default_rng([seed, kind_salt]))


def png_bytes(rgb: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()
