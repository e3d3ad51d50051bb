"""Headless rendering of a World: RGB, metric depth and per-pixel class/instance labels.

Two OpenGL passes per frame: a shaded pass whose colour and depth buffers are read together,
and a segmentation pass (MuJoCo's id-colour mode) whose colours encode the scene-geom index,
mapped back to MuJoCo geom ids and through the World's lookup tables to class and instance.

With a software renderer the cost grows with the number of geoms drawn, not with the world's
size, so each frame first hides every geom whose bounding sphere lies beyond ``view_range``
or outside the horizontal field of view (the geom is moved to a hidden geom group, which
``mjv_updateScene`` skips). No fog: MuJoCo fogs per vertex, which greys out whole road slabs.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

import operators.sim  # noqa: F401  (chooses the headless GL backend before mujoco loads)
import mujoco

from operators.common.camera import PinholeCamera

from .classes import CLASS_ID
from .world import World

HIDDEN_GROUP = 5
DEFAULT_VIEW_RANGE = {"indoor": 40.0, "outdoor": 45.0}


@dataclass
class Frame:
    rgb: np.ndarray          # H×W×3 uint8
    depth: np.ndarray        # H×W float32 metres (z along the optical axis), 0 = no depth
    labels: np.ndarray       # H×W int32 class ids
    instances: np.ndarray    # H×W int32 instance ids (0 = none)
    geom_ids: np.ndarray     # H×W int32 MuJoCo geom ids (-1 = background)
    drawn_geoms: int = 0


class Renderer:
    """Renders one World from a camera pose given as OpenCV camera-to-world (R, t)."""

    def __init__(self, world: World, width: int = 320, height: int = 240, fovy: float = 60.0,
                 max_depth: float = 5.0, view_range: float | None = None, cull: bool = True,
                 depth_beyond_max: str = "zero") -> None:
        if width < 8 or height < 8:
            raise ValueError(f"image size too small: {width}x{height}")
        if not (1.0 <= fovy <= 170.0):
            raise ValueError(f"fovy must be in [1, 170] degrees, got {fovy}")
        if depth_beyond_max not in ("zero", "clip"):
            raise ValueError("depth_beyond_max must be 'zero' (no depth) or 'clip' (set to max_depth)")
        self.world = world
        self.width, self.height = int(width), int(height)
        self.max_depth = float(max_depth)
        self.depth_beyond_max = depth_beyond_max
        self.intrinsics = PinholeCamera.from_fovy(self.width, self.height, fovy)
        self.view_range = float(view_range or DEFAULT_VIEW_RANGE[world.kind])
        self.cull = cull

        m = world.model()
        m.vis.global_.offwidth = max(self.width, 16)
        m.vis.global_.offheight = max(self.height, 16)
        m.cam_fovy[0] = fovy
        extent = m.stat.extent
        m.vis.map.zfar = max(m.vis.map.zfar, 1.2 * self.view_range / extent)
        self.model = m
        self.data = mujoco.MjData(m)
        mujoco.mj_forward(m, self.data)

        try:
            self._gl = _gl_context_class()(self.width, self.height)
            self._gl.make_current()
        except Exception as e:  # a missing libEGL/libOSMesa surfaces here, deep in ctypes
            raise RuntimeError(
                f"cannot create a headless OpenGL context (MUJOCO_GL={_gl_name()!r}): {e}. "
                "Install Mesa (Debian: libegl1 libgl1, or libosmesa6 with MUJOCO_GL=osmesa).") from e
        self._con = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_50)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._con.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(m, maxgeom=m.ngeom + 16)
        flags = self._scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = int(world.kind == "outdoor")
        flags[mujoco.mjtRndFlag.mjRND_FOG] = 0
        self._opt = mujoco.MjvOption()
        self._opt.geomgroup[:] = 0
        self._opt.geomgroup[0] = 1
        for i in range(len(self._opt.sitegroup)):
            self._opt.sitegroup[i] = 0
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._cam.fixedcamid = 0
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)

        self._rgb = np.empty((self.height, self.width, 3), np.uint8)
        self._zbuf = np.empty((self.height, self.width), np.float32)
        self._seg = np.empty((self.height, self.width, 3), np.uint8)
        self._geom_xy = np.asarray(self.data.geom_xpos[:, :2], np.float64).copy()
        self._geom_r = np.array([g.bound_radius() for g in world.geoms], np.float64)
        self._geom_class = world.geom_class
        self._geom_inst = world.geom_instance
        self._sky = CLASS_ID["sky"]

    # ---- culling
    def visible_mask(self, cam_xy: np.ndarray, forward_xy: np.ndarray) -> np.ndarray:
        """Geoms whose bounding sphere may be seen: within range and the horizontal view wedge."""
        d = self._geom_xy - cam_xy
        dist = np.hypot(d[:, 0], d[:, 1])
        r = self._geom_r
        near = dist <= r + 0.5
        in_range = dist - r < self.view_range
        n = float(np.hypot(*forward_xy))
        if n < 1e-6:            # looking straight down or up: the wedge test means nothing
            return in_range
        f = forward_xy / n
        cosang = (d @ f) / np.maximum(dist, 1e-9)
        ang = np.arccos(np.clip(cosang, -1.0, 1.0))
        slack = np.arcsin(np.clip(r / np.maximum(dist, 1e-9), 0.0, 1.0))
        half = self.intrinsics.hfov / 2 + math.radians(8.0)
        return in_range & (near | (ang <= half + slack))

    # ---- rendering
    def render(self, R_wc: np.ndarray, t_wc: np.ndarray) -> Frame:
        """Render from an OpenCV camera (x right, y down, z forward) with pose camera-to-world."""
        R = np.asarray(R_wc, np.float64).reshape(3, 3)
        t = np.asarray(t_wc, np.float64).reshape(3)
        m, d, scn = self.model, self.data, self._scene
        if self.cull:
            vis = self.visible_mask(t[:2], R[:2, 2])
            m.geom_group[:] = np.where(vis, 0, HIDDEN_GROUP)
        # MuJoCo cameras look down their -z with y up: flip the OpenCV y and z axes
        d.cam_xpos[0] = t
        d.cam_xmat[0] = (R * np.array([1.0, -1.0, -1.0])).ravel()
        self._gl.make_current()
        mujoco.mjv_updateScene(m, d, self._opt, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL, scn)
        mujoco.mjr_render(self._rect, scn, self._con)
        mujoco.mjr_readPixels(self._rgb, self._zbuf, self._rect, self._con)
        scn.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = 1
        scn.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 1
        try:
            mujoco.mjr_render(self._rect, scn, self._con)
            mujoco.mjr_readPixels(self._seg, None, self._rect, self._con)
        finally:
            scn.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = 0
            scn.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 0

        rgb = np.ascontiguousarray(self._rgb[::-1])
        zb = self._zbuf[::-1]
        near, far = float(scn.camera[0].frustum_near), float(scn.camera[0].frustum_far)
        # reversed-Z buffer (1 at the near plane, 0 at the far plane) back to eye-space z
        z = (near * far) / (zb.astype(np.float64) * (far - near) + near)
        seg = self._seg[::-1].astype(np.int32)
        code = seg[..., 0] | (seg[..., 1] << 8) | (seg[..., 2] << 16)    # scene index + 1, 0 = none
        present = np.unique(code)
        lut = np.full(int(present.max()) + 1, -1, np.int32)
        for c in present[present > 0]:
            lut[c] = scn.geoms[int(c) - 1].objid
        geom_ids = lut[code]
        hit = geom_ids >= 0
        safe = np.where(hit, geom_ids, 0)
        labels = np.where(hit, self._geom_class[safe], self._sky).astype(np.int32)
        instances = np.where(hit, self._geom_inst[safe], 0).astype(np.int32)
        depth = np.where(hit & (z < far * 0.999), z, 0.0).astype(np.float32)
        beyond = depth > self.max_depth
        depth[beyond] = self.max_depth if self.depth_beyond_max == "clip" else 0.0
        return Frame(rgb, depth, labels, instances, geom_ids.astype(np.int32), int(scn.ngeom))

    def close(self) -> None:
        if getattr(self, "_con", None) is not None:
            self._gl.make_current()
            self._con.free()
            self._con = None
        if getattr(self, "_gl", None) is not None:
            self._gl.free()
            self._gl = None

    def __enter__(self) -> "Renderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: GL libraries may already be gone
            pass


def _gl_name() -> str:
    return os.environ.get("MUJOCO_GL", "")


def _gl_context_class():
    """The headless GL context class for MUJOCO_GL, even if ``mujoco`` was imported before the
    variable was set (then ``mujoco.GLContext`` is the windowed GLFW one, useless here)."""
    name = _gl_name().lower().strip()
    if name == "egl":
        from mujoco.egl import GLContext
    elif name == "osmesa":
        from mujoco.osmesa import GLContext
    else:
        GLContext = mujoco.GLContext
    return GLContext
