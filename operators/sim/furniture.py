"""Furniture and street objects as groups of geoms in a local frame.

Every object is built in its own frame: x along its width, y pointing out of its front, the
origin at the centre of its footprint, z up from the floor. A ``Placement`` (where an object
stands and which way it faces) maps that frame into the world, so the object functions never
deal with rotations themselves.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .builder import Builder

FABRICS = [(0.55, 0.25, 0.2), (0.25, 0.35, 0.55), (0.35, 0.5, 0.35), (0.6, 0.55, 0.45),
           (0.45, 0.45, 0.5), (0.7, 0.6, 0.3)]
CUSHIONS = [(0.85, 0.3, 0.25), (0.9, 0.75, 0.3), (0.3, 0.6, 0.75), (0.8, 0.8, 0.8), (0.6, 0.3, 0.6)]
WOODS = [(0.75, 0.6, 0.45), (0.55, 0.4, 0.3), (0.9, 0.8, 0.65), (0.4, 0.3, 0.25)]
CAR_PAINTS = [(0.6, 0.1, 0.1), (0.15, 0.2, 0.45), (0.2, 0.2, 0.22), (0.55, 0.55, 0.58),
              (0.1, 0.35, 0.2), (0.7, 0.55, 0.2)]


@dataclass(frozen=True)
class Placement:
    x: float
    y: float
    yaw: float

    def at(self, lx: float, ly: float) -> tuple[float, float]:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return self.x + c * lx - s * ly, self.y + s * lx + c * ly

    def box(self, b: Builder, inst: int, lx, ly, z, hx, hy, hz, mat, cls=None, kind="solid") -> int:
        x, y = self.at(lx, ly)
        return b.box(inst, (x, y, z), (hx, hy, hz), mat, yaw=self.yaw, cls=cls, kind=kind)

    def cyl(self, b: Builder, inst: int, lx, ly, z, r, hh, mat, axis="z", cls=None) -> int:
        x, y = self.at(lx, ly)
        return b.add("cylinder", inst, (x, y, z), (r, hh), mat, yaw=self.yaw, axis=axis, cls=cls)

    def ell(self, b: Builder, inst: int, lx, ly, z, rx, ry, rz, mat) -> int:
        x, y = self.at(lx, ly)
        return b.add("ellipsoid", inst, (x, y, z), (rx, ry, rz), mat, yaw=self.yaw)


def _pick(rng: np.random.Generator, options):
    return options[int(rng.integers(len(options)))]


# ---------------------------------------------------------------- indoor

def couch(b: Builder, f: Placement, rng, w: float = 2.0, d: float = 0.9, label: str = "",
          cls: str = "couch", n_cushions: int | None = None) -> list[int]:
    """A couch (or an armchair with ``cls="chair"``) with cushions on the seat; returns the ids."""
    inst = b.instance(cls, label)
    m = b.material("fabric", _pick(rng, FABRICS) + (1,))
    f.box(b, inst, 0, 0, 0.22, w / 2, d / 2, 0.22, m)
    f.box(b, inst, 0, -d / 2 + 0.1, 0.63, w / 2, 0.1, 0.19, m)
    for sx in (-1, 1):
        f.box(b, inst, sx * (w / 2 - 0.08), 0.0, 0.56, 0.08, d / 2, 0.12, m)
    ids = [inst]
    n = n_cushions if n_cushions is not None else int(rng.integers(2, 4))
    span = w - 0.45
    for i in range(n):
        c = b.instance("cushion", label)
        lx = -span / 2 + span * (i + 0.5) / n if n > 1 else 0.0
        f.box(b, c, lx, -d / 2 + 0.28, 0.64, 0.2, 0.07, 0.2, b.material("fabric", _pick(rng, CUSHIONS) + (1,)))
        ids.append(c)
    return ids


def chair(b: Builder, f: Placement, rng, label: str = "", mat: str | None = None) -> int:
    inst = b.instance("chair", label)
    m = mat or b.material("wood", _pick(rng, WOODS) + (1,))
    f.box(b, inst, 0, 0, 0.45, 0.22, 0.22, 0.03, m)
    f.box(b, inst, 0, -0.2, 0.74, 0.22, 0.025, 0.26, m)
    for sx in (-1, 1):
        for sy in (-1, 1):
            f.box(b, inst, sx * 0.19, sy * 0.19, 0.21, 0.02, 0.02, 0.21, m)
    return inst


def table(b: Builder, f: Placement, rng, w: float, d: float, h: float = 0.75, label: str = "") -> int:
    inst = b.instance("table", label)
    m = b.material("wood", _pick(rng, WOODS) + (1,))
    f.box(b, inst, 0, 0, h - 0.02, w / 2, d / 2, 0.02, m)
    hl = (h - 0.04) / 2
    for sx in (-1, 1):
        for sy in (-1, 1):
            f.box(b, inst, sx * (w / 2 - 0.06), sy * (d / 2 - 0.06), hl, 0.03, 0.03, hl, m)
    return inst


def plant(b: Builder, f: Placement, rng, label: str = "", big: bool | None = None) -> int:
    inst = b.instance("plant", label)
    big = bool(rng.random() < 0.5) if big is None else big
    pot = b.material("granite", (0.75, 0.45, 0.3, 1))
    leaf = b.material("leaf", (1, 1, 1, 1))
    r = 0.22 if big else 0.16
    f.cyl(b, inst, 0, 0, 0.18, r, 0.18, pot)
    top = 1.15 if big else 0.75
    f.ell(b, inst, 0, 0, top - 0.3, r + 0.12, r + 0.12, 0.35, leaf)
    f.ell(b, inst, 0.05, -0.03, top, r + 0.02, r + 0.02, 0.25, leaf)
    return inst


def tv_on_stand(b: Builder, f: Placement, rng, label: str = "") -> list[int]:
    stand = b.instance("shelf", label)
    f.box(b, stand, 0, 0, 0.25, 0.7, 0.22, 0.25, b.material("wood", _pick(rng, WOODS) + (1,)))
    tv = b.instance("tv", label)
    screen = b.material("screen", (1, 1, 1, 1), uniform=False, specular=0.5, shininess=0.6)
    f.box(b, tv, 0, -0.06, 0.52, 0.14, 0.08, 0.02, b.material("metal", (0.2, 0.2, 0.2, 1)))
    f.box(b, tv, 0, -0.06, 0.92, 0.6, 0.03, 0.36, screen)
    return [stand, tv]


def refrigerator(b: Builder, f: Placement, rng, label: str = "") -> int:
    inst = b.instance("refrigerator", label)
    body = b.material("metal", _pick(rng, [(0.92, 0.92, 0.92), (0.75, 0.77, 0.8), (0.3, 0.3, 0.32)]) + (1,),
                      specular=0.4, shininess=0.5)
    f.box(b, inst, 0, 0, 0.9, 0.4, 0.35, 0.9, body)
    dark = b.material("metal", (0.15, 0.15, 0.15, 1))
    f.box(b, inst, 0.3, 0.37, 1.1, 0.02, 0.02, 0.3, dark)
    f.box(b, inst, 0, 0.352, 1.25, 0.4, 0.004, 0.006, dark)
    return inst


def bed(b: Builder, f: Placement, rng, w: float = 1.6, d: float = 2.1, label: str = "") -> list[int]:
    inst = b.instance("bed", label)
    wood = b.material("wood", _pick(rng, WOODS) + (1,))
    f.box(b, inst, 0, 0, 0.2, w / 2, d / 2, 0.2, wood)
    f.box(b, inst, 0, 0.04, 0.5, w / 2 - 0.03, d / 2 - 0.07, 0.1, b.material("fabric", (0.95, 0.95, 0.92, 1)))
    f.box(b, inst, 0, 0.3, 0.61, w / 2 - 0.01, d / 2 - 0.38, 0.02, b.material("fabric", _pick(rng, FABRICS) + (1,)))
    f.box(b, inst, 0, -d / 2 + 0.04, 0.6, w / 2, 0.04, 0.6, wood)
    ids = [inst]
    n = 2 if w > 1.2 else 1
    for i in range(n):
        c = b.instance("cushion", label)
        lx = 0.0 if n == 1 else (-w / 4 if i == 0 else w / 4)
        f.box(b, c, lx, -d / 2 + 0.33, 0.67, min(0.3, w / 2 - 0.12), 0.17, 0.07,
              b.material("fabric", _pick(rng, CUSHIONS) + (1,)))
        ids.append(c)
    return ids


def shelf(b: Builder, f: Placement, rng, w: float = 1.0, d: float = 0.36, h: float = 1.8, label: str = "") -> int:
    inst = b.instance("shelf", label)
    m = b.material("wood", _pick(rng, WOODS) + (1,))
    for sx in (-1, 1):
        f.box(b, inst, sx * (w / 2 - 0.02), 0, h / 2, 0.02, d / 2, h / 2, m)
    f.box(b, inst, 0, -d / 2 + 0.01, h / 2, w / 2, 0.01, h / 2, m)
    for k in range(4):
        f.box(b, inst, 0, 0, 0.05 + k * (h - 0.1) / 3, w / 2 - 0.04, d / 2, 0.015, m)
    # a row of books on the middle plank gives the shelf its look from afar
    books = b.material("paint", _pick(rng, CUSHIONS) + (1,))
    f.box(b, inst, 0, 0, 0.05 + (h - 0.1) / 3 + 0.13, w / 2 - 0.1, d / 2 - 0.06, 0.11, books)
    return inst


def counter(b: Builder, f: Placement, rng, w: float, label: str = "") -> int:
    inst = b.instance("counter", label)
    f.box(b, inst, 0, 0, 0.43, w / 2, 0.3, 0.43, b.material("paint", _pick(rng, [(0.9, 0.9, 0.88), (0.4, 0.45, 0.5)]) + (1,)))
    f.box(b, inst, 0, 0.0, 0.88, w / 2 + 0.01, 0.32, 0.02, b.material("granite", (1, 1, 1, 1)))
    return inst


def rug(b: Builder, f: Placement, rng, w: float, d: float, label: str = "") -> int:
    inst = b.instance("rug", label)
    f.box(b, inst, 0, 0, 0.004, w / 2, d / 2, 0.004, b.material("rug", _pick(rng, FABRICS) + (1,), uniform=False),
          kind="ground")
    return inst


def lamp(b: Builder, f: Placement, rng, label: str = "") -> int:
    inst = b.instance("lamp", label)
    metal = b.material("metal", (0.3, 0.3, 0.3, 1))
    f.cyl(b, inst, 0, 0, 0.02, 0.16, 0.02, metal)
    f.cyl(b, inst, 0, 0, 0.8, 0.02, 0.78, metal)
    f.cyl(b, inst, 0, 0, 1.6, 0.2, 0.14, b.material("fabric", (0.95, 0.9, 0.75, 1)))
    return inst


# ---------------------------------------------------------------- outdoor

def tree(b: Builder, x: float, y: float, rng, label: str = "") -> int:
    inst = b.instance("tree", label)
    h = float(rng.uniform(2.6, 3.6))
    r = float(rng.uniform(0.14, 0.24))
    b.add("cylinder", inst, (x, y, h / 2), (r, h / 2), b.material("bark", (1, 1, 1, 1)))
    leaf = b.material("leaf", _pick(rng, [(1, 1, 1), (0.8, 0.95, 0.7), (0.9, 1.0, 0.8)]) + (1,))
    cr = float(rng.uniform(1.4, 2.2))
    b.add("ellipsoid", inst, (x, y, h + cr * 0.6), (cr, cr, cr * 0.9), leaf)
    dx, dy = rng.uniform(-0.5, 0.5, 2)
    b.add("sphere", inst, (x + dx, y + dy, h + cr * 1.3), (cr * 0.7,), leaf)
    return inst


def bush(b: Builder, x: float, y: float, rng, label: str = "") -> int:
    inst = b.instance("bush", label)
    r = float(rng.uniform(0.5, 0.9))
    b.add("ellipsoid", inst, (x, y, r * 0.6), (r, r * float(rng.uniform(0.7, 1.0)), r * 0.7),
          b.material("leaf", (0.8, 0.9, 0.7, 1)), yaw=float(rng.uniform(0, math.pi)))
    return inst


def bench(b: Builder, f: Placement, rng, label: str = "") -> int:
    inst = b.instance("bench", label)
    wood = b.material("slats", (0.8, 0.65, 0.45, 1))
    metal = b.material("metal", (0.25, 0.25, 0.27, 1))
    f.box(b, inst, 0, 0.05, 0.45, 0.9, 0.22, 0.03, wood)
    f.box(b, inst, 0, -0.2, 0.75, 0.9, 0.03, 0.2, wood)
    for sx in (-1, 1):
        f.box(b, inst, sx * 0.8, 0.0, 0.22, 0.03, 0.25, 0.22, metal)
    return inst


def car(b: Builder, f: Placement, rng, minivan: bool = False, label: str = "") -> int:
    """A car along local x (its length), or a taller white minivan."""
    inst = b.instance("minivan" if minivan else "car", label)
    paint = (0.95, 0.95, 0.95) if minivan else _pick(rng, CAR_PAINTS)
    # the minivan is white whatever the world's shades (tasks name it "the white minivan")
    body = b.material("paint", paint + (1,), specular=0.5, shininess=0.7, jitter=not minivan)
    glass = b.material("screen", (0.6, 0.7, 0.8, 1), uniform=False, specular=0.6, shininess=0.8)
    tyre = b.material("asphalt", (0.5, 0.5, 0.5, 1))
    length, width = (4.9, 1.95) if minivan else (4.3, 1.8)
    f.box(b, inst, 0, 0, 0.62, length / 2, width / 2, 0.32, body)
    if minivan:
        f.box(b, inst, -0.25, 0, 1.33, length / 2 - 0.45, width / 2 - 0.06, 0.4, body)
        f.box(b, inst, -0.25, 0, 1.36, length / 2 - 0.43, width / 2 - 0.08, 0.28, glass)
    else:
        f.box(b, inst, -0.2, 0, 1.13, length / 2 - 1.0, width / 2 - 0.1, 0.2, glass)
    for sx in (-1, 1):
        for sy in (-1, 1):
            f.cyl(b, inst, sx * (length / 2 - 0.8), sy * (width / 2 - 0.1), 0.33, 0.33, 0.11, tyre, axis="y")
    return inst


def traffic_cone(b: Builder, x: float, y: float, label: str = "") -> int:
    inst = b.instance("traffic cone", label)
    m = b.material("cone", (1, 1, 1, 1), uniform=False)
    b.box(inst, (x, y, 0.02), (0.22, 0.22, 0.02), m)
    b.add("cylinder", inst, (x, y, 0.18), (0.16, 0.14), m)
    b.add("cylinder", inst, (x, y, 0.5), (0.08, 0.2), m)
    return inst


def barrier(b: Builder, f: Placement, rng, w: float = 2.0, label: str = "") -> int:
    inst = b.instance("barrier", label)
    stripe = b.material("hazard", (1, 1, 1, 1), uniform=False)
    f.box(b, inst, 0, 0, 0.85, w / 2, 0.04, 0.15, stripe)
    f.box(b, inst, 0, 0, 0.45, w / 2, 0.04, 0.1, stripe)
    metal = b.material("metal", (0.8, 0.8, 0.8, 1))
    for sx in (-1, 1):
        f.box(b, inst, sx * (w / 2 - 0.1), 0, 0.5, 0.04, 0.3, 0.5, metal)
    return inst


def lamp_post(b: Builder, x: float, y: float, label: str = "") -> int:
    inst = b.instance("lamp post", label)
    metal = b.material("metal", (0.25, 0.27, 0.3, 1))
    b.add("cylinder", inst, (x, y, 2.0), (0.07, 2.0), metal)
    b.add("sphere", inst, (x, y, 4.1), (0.25,), b.material("paint", (1.0, 0.97, 0.85, 1)))
    return inst
