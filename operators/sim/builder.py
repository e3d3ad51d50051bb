"""A small scene builder: geoms with a class and an instance, materials, regions -> MJCF.

World generators describe a world as a flat list of :class:`Geom` records (all static, in the
world body, so the MuJoCo geom id is the record's index) plus named 2-D regions. The builder
owns the lookup tables the renderer needs (geom -> class, geom -> instance) and the 2-D
footprints the ground truth needs, so the three can never disagree.
"""
from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field

import numpy as np

from .classes import CLASS_ID, class_id
from .textures import make_texture, png_bytes

# How a geom takes part in the 2-D world: "solid" blocks the robot where it overlaps the
# body's height band; "ground" never blocks; "water" blocks everywhere unless a "deck"
# covers it; "deck" is walkable ground that clears water beneath it.
KINDS = ("solid", "ground", "water", "deck")


@dataclass(frozen=True)
class Geom:
    type: str                                # box | cylinder | sphere | ellipsoid | capsule
    pos: tuple[float, float, float]
    size: tuple[float, ...]                  # MuJoCo semantics (half sizes, radius, half length)
    yaw: float
    axis: str                                # long axis of cylinders/capsules in the local frame
    material: str
    cls: int
    inst: int
    kind: str = "solid"

    def z_range(self) -> tuple[float, float]:
        z = self.pos[2]
        if self.type == "box":
            h = self.size[2]
        elif self.type in ("cylinder", "capsule"):
            h = self.size[1] + (self.size[0] if self.type == "capsule" else 0.0) if self.axis == "z" else self.size[0]
        elif self.type == "sphere":
            h = self.size[0]
        else:
            h = self.size[2]
        return z - h, z + h

    def footprint(self) -> tuple[str, tuple[float, ...]]:
        """2-D shape under the geom: ("rect", (cx, cy, hx, hy, yaw, round)) or ("circle", (cx, cy, r)).

        A lying capsule is exactly a stadium (hy 0, round r). An ellipsoid's widest section, the
        ellipse with semi-axes a >= b, becomes the stadium of half-length a - b and radius b:
        equal at the tips and on the minor axis, at most 0.065·a outside the ellipse in between
        for b = 0.7·a (the flattest bush), 0.09·a for b = 0.5·a. The bounding rectangle used before
        stuck out 0.28–0.41·a at its corners, where nothing is drawn: the robot "hit" bushes that
        its map (and the rendering) showed it clearing."""
        x, y = self.pos[0], self.pos[1]
        if self.type == "box":
            return "rect", (x, y, self.size[0], self.size[1], self.yaw, 0.0)
        if self.type in ("cylinder", "capsule"):
            r, h = self.size[0], self.size[1]
            if self.axis == "z":
                return "circle", (x, y, r)
            if self.type == "capsule":
                hx, hy = (h, 0.0) if self.axis == "x" else (0.0, h)
                return "rect", (x, y, hx, hy, self.yaw, r)
            hx, hy = (h, r) if self.axis == "x" else (r, h)
            return "rect", (x, y, hx, hy, self.yaw, 0.0)
        if self.type == "sphere":
            return "circle", (x, y, self.size[0])
        if self.type == "ellipsoid":
            a, b = self.size[0], self.size[1]
            if abs(a - b) < 1e-9:
                return "circle", (x, y, a)
            if a >= b:
                return "rect", (x, y, a - b, 0.0, self.yaw, b)
            return "rect", (x, y, 0.0, b - a, self.yaw, a)
        return "rect", (x, y, self.size[0], self.size[1], self.yaw, 0.0)

    def bound_radius(self) -> float:
        """Radius of a sphere around ``pos`` that holds the whole geom (for view culling)."""
        s = self.size
        if self.type == "box":
            return math.sqrt(s[0] ** 2 + s[1] ** 2 + s[2] ** 2)
        if self.type in ("cylinder", "capsule"):
            return math.hypot(s[0], s[1]) + (s[0] if self.type == "capsule" else 0.0)
        if self.type == "sphere":
            return s[0]
        return max(s)

    def quat(self) -> tuple[float, float, float, float]:
        """Orientation (w, x, y, z): yaw about z, after tipping a cylinder onto ``axis``."""
        cy, sy = math.cos(self.yaw / 2), math.sin(self.yaw / 2)
        yaw_q = (cy, 0.0, 0.0, sy)
        if self.axis == "z" or self.type not in ("cylinder", "capsule"):
            return yaw_q
        c = math.sqrt(0.5)
        tip = (c, 0.0, c, 0.0) if self.axis == "x" else (c, -c, 0.0, 0.0)
        return _qmul(yaw_q, tip)


def _qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


@dataclass
class Instance:
    id: int
    cls: str
    label: str = ""        # e.g. the room it stands in, "white minivan"
    geoms: list[int] = field(default_factory=list)


@dataclass(frozen=True)
class Material:
    texture: str
    rgba: tuple[float, float, float, float]
    repeat: tuple[float, float]
    uniform: bool
    specular: float
    shininess: float


def _variety_rng(seed: int, *salt) -> np.random.Generator:
    """A stream of its own for the look of a world (colours, light), apart from the layout's
    stream, so that variety never moves an object: same seed, same draws."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(repr(salt).encode())])


def jitter_colour(seed: int, texture: str, rgb: tuple[float, ...]) -> tuple[float, float, float]:
    """A world's own shade of a material colour: brightness ×[0.75, 1.15] and each channel
    ×[0.9, 1.1], drawn from the world seed and the material (the same material always gets the
    same shade within one world; other seeds get other shades)."""
    r = _variety_rng(seed, "colour", texture, tuple(round(float(c), 4) for c in rgb[:3]))
    gain = r.uniform(0.75, 1.15) * r.uniform(0.9, 1.1, 3)
    return tuple(float(min(1.0, max(0.0, c * g))) for c, g in zip(rgb[:3], gain))


def lighting(seed: int, ambient: float, light_dir) -> dict:
    """A world's light: ambient ×[0.8, 1.2], headlight and sun strength, the sun's direction,
    and the sky's two gradient colours, all drawn from the seed."""
    r = _variety_rng(seed, "light")
    az = r.uniform(0.0, 2 * math.pi)
    horiz = math.hypot(light_dir[0], light_dir[1]) * r.uniform(0.5, 1.5)
    sky_top = np.clip(np.array([0.55, 0.7, 0.92]) * r.uniform(0.8, 1.1) + r.uniform(-0.06, 0.06, 3), 0, 1)
    sky_low = np.clip(np.array([0.92, 0.95, 1.0]) * r.uniform(0.85, 1.05) + r.uniform(-0.04, 0.04, 3), 0, 1)
    return {"ambient": float(ambient * r.uniform(0.8, 1.2)), "headlight": float(r.uniform(0.25, 0.45)),
            "sun": float(r.uniform(0.4, 0.7)),
            "dir": (horiz * math.cos(az), horiz * math.sin(az), float(light_dir[2])),
            "sky": (tuple(float(c) for c in sky_top), tuple(float(c) for c in sky_low))}


class Builder:
    """Collects geoms, instances, materials and regions of one world.

    With ``variety`` (the default) material colours and the light get a per-world shade drawn
    from ``texture_seed`` (:func:`jitter_colour`, :func:`lighting`); the textures themselves
    are drawn from the same seed. A material whose colour is what it is (a white minivan)
    passes ``jitter=False``.
    """

    def __init__(self, texture_seed: int, variety: bool = True) -> None:
        self.texture_seed = texture_seed
        self.variety = bool(variety)
        self.geoms: list[Geom] = []
        self.instances: list[Instance] = [Instance(0, "unknown")]
        self.materials: dict[Material, str] = {}
        self.regions: dict[str, list[tuple[float, float, float, float]]] = {}

    # ---- records
    def instance(self, cls: str, label: str = "") -> int:
        class_id(cls)
        inst = Instance(len(self.instances), cls, label)
        self.instances.append(inst)
        return inst.id

    def material(self, texture: str, rgba=(1, 1, 1, 1), repeat=(1.0, 1.0), uniform: bool = True,
                 specular: float = 0.1, shininess: float = 0.2, jitter: bool = True) -> str:
        if self.variety and jitter:
            rgba = (*jitter_colour(self.texture_seed, texture, tuple(rgba)), *tuple(rgba)[3:4])
        key = Material(texture, tuple(float(c) for c in rgba), (float(repeat[0]), float(repeat[1])),
                       uniform, float(specular), float(shininess))
        if key not in self.materials:
            self.materials[key] = f"m{len(self.materials)}"
        return self.materials[key]

    def add(self, gtype: str, inst: int, pos, size, material: str, *, yaw: float = 0.0,
            axis: str = "z", kind: str = "solid", cls: str | None = None) -> int:
        """Add one geom of instance ``inst`` (class from the instance unless ``cls`` is given)."""
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        c = CLASS_ID[cls] if cls is not None else CLASS_ID[self.instances[inst].cls]
        g = Geom(gtype, (float(pos[0]), float(pos[1]), float(pos[2])), tuple(float(s) for s in size),
                 float(yaw), axis, material, c, inst, kind)
        self.geoms.append(g)
        self.instances[inst].geoms.append(len(self.geoms) - 1)
        return len(self.geoms) - 1

    def box(self, inst: int, center, half, material: str, yaw: float = 0.0, kind: str = "solid",
            cls: str | None = None) -> int:
        return self.add("box", inst, center, half, material, yaw=yaw, kind=kind, cls=cls)

    def slab(self, inst: int, x0: float, y0: float, x1: float, y1: float, z_top: float, thick: float,
             material: str, kind: str = "ground", cls: str | None = None) -> int:
        """An axis-aligned box from (x0, y0) to (x1, y1) whose top face is at ``z_top``."""
        return self.box(inst, ((x0 + x1) / 2, (y0 + y1) / 2, z_top - thick / 2),
                        (abs(x1 - x0) / 2, abs(y1 - y0) / 2, thick / 2), material, kind=kind, cls=cls)

    def region(self, name: str, x0: float, y0: float, x1: float, y1: float) -> None:
        self.regions.setdefault(name, []).append((min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)))

    def mark(self) -> tuple[int, int]:
        """A point to :meth:`rollback` to (used to undo an object that does not fit)."""
        return len(self.geoms), len(self.instances)

    def rollback(self, mark: tuple[int, int]) -> None:
        ng, ni = mark
        del self.geoms[ng:]
        del self.instances[ni:]
        for inst in self.instances:
            inst.geoms = [g for g in inst.geoms if g < ng]

    # ---- lookup tables
    def geom_class(self) -> np.ndarray:
        return np.array([g.cls for g in self.geoms], np.int32)

    def geom_instance(self) -> np.ndarray:
        return np.array([g.inst for g in self.geoms], np.int32)

    # ---- MJCF
    def to_mjcf(self, *, name: str, sky: bool, extent: float, zfar_m: float,
                ambient: float, light_dir=(0.3, 0.2, -1.0), offsize=(640, 480)) -> tuple[str, dict[str, bytes]]:
        assets: dict[str, bytes] = {}
        tex_xml, mat_xml = [], []
        used = sorted({m.texture for m in self.materials})
        for kind in used:
            fname = f"tex_{kind}.png"
            assets[fname] = png_bytes(make_texture(kind, self.texture_seed))
            tex_xml.append(f'<texture name="t_{kind}" type="2d" file="{fname}"/>')
        for m, mname in self.materials.items():
            rgba = " ".join(f"{c:.3g}" for c in m.rgba)
            mat_xml.append(
                f'<material name="{mname}" texture="t_{m.texture}" rgba="{rgba}" '
                f'texrepeat="{m.repeat[0]:.4g} {m.repeat[1]:.4g}" texuniform="{"true" if m.uniform else "false"}" '
                f'specular="{m.specular:.3g}" shininess="{m.shininess:.3g}"/>')
        sky_rgb = ((0.55, 0.7, 0.92), (0.92, 0.95, 1.0))
        head = 0.35
        sun = (0.55, 0.55, 0.52)
        if self.variety:
            light = lighting(self.texture_seed, ambient, light_dir)
            ambient, head, light_dir, sky_rgb = light["ambient"], light["headlight"], light["dir"], light["sky"]
            sun = (light["sun"], light["sun"], light["sun"] * 0.95)
        if sky:
            rgb1, rgb2 = (" ".join(f"{c:.3g}" for c in v) for v in sky_rgb)
            tex_xml.append(f'<texture type="skybox" builtin="gradient" rgb1="{rgb1}" '
                           f'rgb2="{rgb2}" width="64" height="64"/>')
        geom_xml = []
        for g in self.geoms:
            size = " ".join(f"{s:.4g}" for s in g.size)
            pos = " ".join(f"{p:.4f}" for p in g.pos)
            q = g.quat()
            quat = "" if q == (1.0, 0.0, 0.0, 0.0) else ' quat="' + " ".join(f"{c:.6f}" for c in q) + '"'
            geom_xml.append(f'<geom type="{g.type}" pos="{pos}" size="{size}"{quat} material="{g.material}"/>')
        znear = 0.04 / extent  # map.znear/zfar are fractions of the model extent
        zfar = zfar_m / extent
        ldx, ldy, ldz = light_dir
        xml = f"""<mujoco model="{name}">
  <compiler angle="radian"/>
  <statistic extent="{extent:.4g}" center="0 0 0"/>
  <option timestep="0.01"/>
  <visual>
    <quality offsamples="0" shadowsize="0" numslices="12" numstacks="6" numquads="1"/>
    <global offwidth="{offsize[0]}" offheight="{offsize[1]}" fovy="60"/>
    <map znear="{znear:.6g}" zfar="{zfar:.6g}"/>
    <headlight ambient="{ambient:.3g} {ambient:.3g} {ambient:.3g}" diffuse="{head:.3g} {head:.3g} {head:.3g}" specular="0 0 0"/>
  </visual>
  <default><geom contype="0" conaffinity="0"/></default>
  <asset>
    {chr(10).join('    ' + t for t in tex_xml).strip()}
    {chr(10).join('    ' + t for t in mat_xml).strip()}
  </asset>
  <worldbody>
    <light directional="true" castshadow="false" dir="{ldx:.4g} {ldy:.4g} {ldz:.4g}" diffuse="{sun[0]:.3g} {sun[1]:.3g} {sun[2]:.3g}" specular="0.05 0.05 0.05"/>
    <camera name="robot" pos="0 0 1" xyaxes="0 -1 0 0 0 1" fovy="60"/>
{chr(10).join('    ' + t for t in geom_xml)}
  </worldbody>
</mujoco>
"""
        return xml, assets
