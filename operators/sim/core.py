"""The simulator without any transport: a World, a base, odometry, a camera, and sim time.

Time is an integer count of nanoseconds advanced by a fixed physics step. At each step the
sensors that are due (on their own fixed schedules in sim time) sample the state first, then
the base integrates the held command — so the first frame and odometry are at t = 0, and a
command received between steps applies from the next step on.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import msgspec
import numpy as np

from .depth_noise import StereoDepthParams, stereo_depth
from .geometry import camera_pose
from .kinematics import Base
from .odometry import Correction, DriftingOdometry, DriftParams
from .world import World


class SimConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The simulated robot's settings, defined once: the sim operator's Params extend this struct
    (``operators.sim.operator``), so these are also the names a graph's ``params:`` uses."""

    width: int = 320
    height: int = 240
    fovy: float = 60.0                    # vertical field of view, degrees
    max_depth: float = 5.0
    depth_beyond_max: str = "zero"        # zero (no depth) | clip (= max_depth)
    camera_hz: float = 10.0               # in sim time
    physics_hz: float = 100.0
    odom_hz: float = 50.0
    robot_radius: float = 0.3
    camera_height: float = 0.8
    camera_pitch_deg: float = 10.0        # downward
    camera_forward: float = 0.15
    view_range: float = 0.0               # 0: the world's default culling range
    render: bool = True                   # false: no camera (kinematics and odometry only)
    # honest sensing (the mission graphs turn it on). The defaults are the models' own, defined
    # and sourced once in operators/sim/odometry.py (DriftParams) and depth_noise.py (StereoDepthParams)
    drift: bool = False                   # VIO-like drifting odometry (else ground-truth poses)
    drift_v_scale_std: float = DriftParams.v_scale_std   # ~1 % of the distance travelled
    drift_w_bias_std: float = DriftParams.w_bias_std     # rad/s yaw-rate bias
    drift_v_noise: float = DriftParams.v_noise
    drift_w_noise: float = DriftParams.w_noise
    loop_closures: bool = True            # with drift: corrections when a place is revisited
    loop_closure_prob: float = DriftParams.loop_closure_prob  # a revisit is recognised with this probability
    loop_radius_m: float = DriftParams.loop_radius_m
    loop_min_travel_m: float = DriftParams.loop_min_travel_m
    stereo_depth: bool = False            # stereo-like depth (noise ~ range^2, holes) else clean
    stereo_baseline_m: float = StereoDepthParams.baseline_m
    stereo_disparity_std_px: float = StereoDepthParams.disparity_std_px
    stereo_min_depth: float = StereoDepthParams.min_depth
    stereo_texture_min: float = StereoDepthParams.texture_min  # grey-level std below which a window has no texture
    stereo_edge_rel: float = StereoDepthParams.edge_rel

    @property
    def drift_params(self) -> DriftParams:
        return DriftParams(v_scale_std=self.drift_v_scale_std, w_bias_std=self.drift_w_bias_std,
                           v_noise=self.drift_v_noise, w_noise=self.drift_w_noise,
                           loop_closure_prob=self.loop_closure_prob if self.loop_closures else 0.0,
                           loop_radius_m=self.loop_radius_m, loop_min_travel_m=self.loop_min_travel_m)

    @property
    def stereo_params(self) -> StereoDepthParams:
        return StereoDepthParams(baseline_m=self.stereo_baseline_m, disparity_std_px=self.stereo_disparity_std_px,
                                 min_depth=self.stereo_min_depth, texture_min=self.stereo_texture_min,
                                 edge_rel=self.stereo_edge_rel)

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
                                     self.cfg.view_range or None, depth_beyond_max=self.cfg.depth_beyond_max)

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
                if self.cfg.stereo_depth:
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
