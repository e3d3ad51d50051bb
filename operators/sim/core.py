"""The simulator without any transport: a World, a base, odometry, a camera, and sim time.

Time is an integer count of nanoseconds advanced by a fixed physics step. At each step the
sensors that are due (on their own fixed schedules in sim time) sample the state first, then
the base integrates the held command — so the first frame and odometry are at t = 0, and a
command received between steps applies from the next step on.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .depth_noise import StereoDepthParams, stereo_depth
from .geometry import camera_pose
from .kinematics import Base
from .odometry import Correction, DriftingOdometry, DriftParams
from .world import World


@dataclass
class SimConfig:
    width: int = 320
    height: int = 240
    fovy: float = 60.0
    max_depth: float = 5.0
    depth_beyond_max: str = "zero"
    camera_hz: float = 10.0
    physics_hz: float = 100.0
    odom_hz: float = 50.0
    robot_radius: float = 0.3
    camera_height: float = 0.8
    camera_pitch_deg: float = 10.0
    camera_forward: float = 0.15
    view_range: float | None = None
    render: bool = True
    drift: bool = False
    drift_params: DriftParams = field(default_factory=DriftParams)
    stereo: bool = False                # stereo-like depth (noise ∝ range², holes) instead of clean
    stereo_params: StereoDepthParams = field(default_factory=StereoDepthParams)

    def check(self) -> None:
        for name in ("camera_hz", "physics_hz", "odom_hz", "max_depth", "robot_radius"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.camera_hz > self.physics_hz or self.odom_hz > self.physics_hz:
            raise ValueError("camera_hz and odom_hz cannot exceed physics_hz (sensors sample on physics steps)")
        self.drift_params.check()
        self.stereo_params.check()


@dataclass
class OdomSample:
    stamp_ns: int
    x: float
    y: float
    theta: float
    v: float
    w: float
    true_x: float
    true_y: float
    true_theta: float


@dataclass
class FrameSample:
    stamp_ns: int
    frame: object              # render.Frame
    R_wc: np.ndarray           # camera-to-world from the odometry estimate (what a robot knows)
    t_wc: np.ndarray


@dataclass
class CollisionEvent:
    stamp_ns: int
    count: int
    x: float
    y: float
    what: str


@dataclass
class StepOutputs:
    odom: list[OdomSample] = field(default_factory=list)
    frames: list[FrameSample] = field(default_factory=list)
    collisions: list[CollisionEvent] = field(default_factory=list)
    corrections: list[Correction] = field(default_factory=list)

    def extend(self, other: "StepOutputs") -> None:
        self.odom += other.odom
        self.frames += other.frames
        self.collisions += other.collisions
        self.corrections += other.corrections


class SimCore:
    def __init__(self, world: World, cfg: SimConfig | None = None,
                 start: tuple[float, float, float] | None = None) -> None:
        self.cfg = cfg or SimConfig()
        self.cfg.check()
        self.world = world
        sx, sy, sth = start if start is not None else world.start
        if not world.free(sx, sy, self.cfg.robot_radius):
            raise ValueError(f"start pose ({sx:.2f}, {sy:.2f}) collides with "
                             f"{world.collision_class(world.collision(sx, sy, self.cfg.robot_radius))!r}")
        self.base = Base(world, sx, sy, sth, self.cfg.robot_radius)
        self.odo = (DriftingOdometry(sx, sy, sth, self.cfg.drift_params, world.seed) if self.cfg.drift else None)
        self._depth_rng = np.random.default_rng([int(world.seed), 4099])
        self.dt_ns = int(round(1e9 / self.cfg.physics_hz))
        self.cam_period = int(round(1e9 / self.cfg.camera_hz))
        self.odom_period = int(round(1e9 / self.cfg.odom_hz))
        self.t_ns = 0
        self._next_cam = 0
        self._next_odom = 0
        self.cmd = (0.0, 0.0)
        self.renderer = None
        if self.cfg.render:
            from .render import Renderer
            self.renderer = Renderer(world, self.cfg.width, self.cfg.height, self.cfg.fovy, self.cfg.max_depth,
                                     self.cfg.view_range, depth_beyond_max=self.cfg.depth_beyond_max)

    # ---- state
    def set_cmd(self, v: float, w: float) -> None:
        if not (math.isfinite(v) and math.isfinite(w)):
            raise ValueError(f"non-finite command v={v} w={w}")
        self.cmd = (float(v), float(w))

    def estimate(self) -> tuple[float, float, float]:
        if self.odo is None:
            return self.base.x, self.base.y, self.base.theta
        return self.odo.x, self.odo.y, self.odo.theta

    def camera(self, estimated: bool = False) -> tuple[np.ndarray, np.ndarray]:
        x, y, th = self.estimate() if estimated else (self.base.x, self.base.y, self.base.theta)
        c = self.cfg
        return camera_pose(x, y, th, c.camera_height, math.radians(c.camera_pitch_deg), c.camera_forward)

    @property
    def intrinsics(self):
        from operators.common.camera import PinholeCamera
        return PinholeCamera.from_fovy(self.cfg.width, self.cfg.height, self.cfg.fovy)

    # ---- time
    def step(self) -> StepOutputs:
        out = StepOutputs()
        t = self.t_ns
        if t >= self._next_odom:
            ex, ey, eth = self.estimate()
            b = self.base
            out.odom.append(OdomSample(t, ex, ey, eth, b.v, b.w, b.x, b.y, b.theta))
            self._next_odom += self.odom_period
        if t >= self._next_cam:
            if self.renderer is not None:
                R, tt = self.camera(estimated=False)
                frame = self.renderer.render(R, tt)
                if self.cfg.stereo:
                    frame = replace(frame, depth=stereo_depth(frame.depth, frame.rgb, self.intrinsics.fx,
                                                              self.cfg.max_depth, self.cfg.stereo_params,
                                                              self._depth_rng))
                Re, te = self.camera(estimated=True)
                out.frames.append(FrameSample(t, frame, Re, te))
            self._next_cam += self.cam_period
        v, w = self.cmd
        dt = self.dt_ns * 1e-9
        res = self.base.step(v, w, dt)
        if res.new_collision:
            out.collisions.append(CollisionEvent(t + self.dt_ns, self.base.collisions, self.base.x, self.base.y,
                                                 self.world.collision_class(res.geom)))
        if self.odo is not None:
            self.odo.step(self.base.v, self.base.w, dt)
        self.t_ns += self.dt_ns
        if self.odo is not None:
            corr = self.odo.maybe_close(self.t_ns, self.base.x, self.base.y, self.base.theta)
            if corr is not None:
                out.corrections.append(corr)
        return out

    def advance(self, n_steps: int) -> StepOutputs:
        out = StepOutputs()
        for _ in range(int(n_steps)):
            out.extend(self.step())
        return out

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None
