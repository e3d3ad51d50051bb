"""The sim operator: owns sim time, moves the base from ``cmd_vel``, publishes the sensors.

Sim time advances in rounds of ``real_time_factor / tick_hz`` sim seconds (fixed physics steps
inside). Who starts a round is ``drive``:

- ``wall`` (default): the sim paces itself, one round every ``1 / tick_hz`` wall seconds, in
  its own thread. It is the clock of a ``clock: sim`` graph, so it cannot wait for a timer on
  that clock. When a round takes longer than its slot the sim does not catch up: sim time
  then runs slower than ``real_time_factor`` × wall time, and nothing downstream sees frames
  arrive faster than it was promised.
  With a ``pace`` input and ``pace_lead_s > 0`` the sim also never runs more than
  ``pace_lead_s`` sim seconds ahead of the newest stamp on ``pace`` (wire the mapper's
  ``map_stats``): on a loaded machine sim time slows down to what perception keeps up with,
  instead of the robot driving on a map that is minutes old. A ``pace`` source silent for
  ``pace_timeout_s`` wall seconds (a crashed node) is waited for no longer, with a warning.
- ``tick``: one round per ``tick`` input (tests, lock-step runs, a wall-clock timer).

Everything published is stamped with sim time; ``clock`` carries it every round.
"""
from __future__ import annotations

import math
import threading
import time

from atlas_flow.messages import Clock, Message, NDArray, Tick
from atlas_flow.operator import Operator
from operators.common.geometry import matrix_to_quat, yaw_quat
from operators.msgs import RGBD, Collisions, Odometry, Pose, PoseCorrection, Twist

from . import checkpoint as ck
from . import render  # noqa: F401  (MuJoCo and its GL bindings: imported once in the zygote, not per restart)
from .classes import CLASSES
from .core import SimConfig, SimCore
from .world import generate


class Sim(Operator):
    class Params(SimConfig, frozen=True, forbid_unknown_fields=True):
        """The simulated robot (:class:`~operators.sim.core.SimConfig`) and the operator's own settings."""

        world: str = "indoor"                 # indoor | outdoor
        seed: int = 0
        scale: float = 1.0                    # < 1: a smaller world from the same generator
        labels: bool = True                   # publish class/instance labels (privileged)
        tick_hz: float = 20.0                 # the rate of the timer wired to `tick`
        real_time_factor: float = 1.0         # sim seconds per wall second, at full speed
        start: str | list[float] = "auto"     # "auto" (the world's free start) or [x, y, theta]
        max_sim_s: float = 0.0                # stop the graph after this much sim time (0: never)
        drive: str = "wall"                   # wall (self-paced) | tick (one round per tick input)
        pace_lead_s: float = 0.0              # never more than this many sim s ahead of `pace` (0: off)
        pace_timeout_s: float = 300.0         # ... unless `pace` has been silent this long (wall s)
        pace_resend_s: float = 10.0           # `pace` silent this long (wall s): send the newest camera frame again
                                              # (a restarted mapper lost the frames it was owed; 0: never)
        checkpoint: str = "auto"              # auto: <run dir>/sim-checkpoint.json when the launcher gives one; "": off
        checkpoint_every_s: float = 0.5       # sim seconds between checkpoints (a restart goes back at most this much)
        save_places: str = ""                 # with drift: write the odometry's places here at the end (a map's run)
        prior_places: str = ""                # with drift: places an earlier run saved; revisiting one relocalises
                                              # the estimate into that run's frame (the map it saved; odometry.py)

    inputs = {"cmd_vel": Twist, "tick": Tick, "pace": Message}
    outputs = {"rgbd": RGBD, "odom": Odometry, "clock": Clock, "collisions": Collisions,
               "pose_correction": PoseCorrection}

    def setup(self) -> None:
        p = self.params
        if p.tick_hz <= 0 or p.real_time_factor <= 0:
            raise ValueError("tick_hz and real_time_factor must be > 0")
        if p.pace_lead_s < 0 or p.pace_timeout_s <= 0:
            raise ValueError("pace_lead_s must be >= 0 and pace_timeout_s > 0")
        if p.drive not in ("wall", "tick"):
            raise ValueError(f"drive must be 'wall' or 'tick', got {p.drive!r}")
        if isinstance(p.start, str):
            if p.start != "auto":
                raise ValueError(f"start must be 'auto' or [x, y, theta], got {p.start!r}")
            self._start = None
        else:
            if len(p.start) != 3:
                raise ValueError(f"start must be [x, y, theta], got {p.start!r}")
            self._start = (float(p.start[0]), float(p.start[1]), float(p.start[2]))
        self.world = generate(p.world, p.seed, p.scale)
        self._cfg: SimConfig = p
        self._steps_per_round = p.real_time_factor * p.physics_hz / p.tick_hz
        self._acc = 0.0
        self._classes = list(CLASSES)
        self._lock = threading.Lock()
        self._paced = threading.Condition()
        self._pace_ns: int | None = None          # newest stamp seen on `pace`
        self._pace_wall = time.monotonic()
        self._pace_lost = False                   # timed out: run free until `pace` speaks again
        self.pace_waits_s = 0.0                   # wall time spent waiting for `pace`
        self._last_rgbd: RGBD | None = None
        self._checkpoint = ck.checkpoint_path(p.checkpoint)
        self._world_id = {"world": p.world, "seed": p.seed, "scale": p.scale}
        self._checkpoint_ns = 0  # sim time of the newest checkpoint
        self.frames_resent = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.core: SimCore | None = None
        self.log.info("sim world %s", self.world.summary())
        if p.drive == "tick":
            self._make_core()
            return
        # The GL context belongs to the thread that renders, so the core is built there.
        ready = threading.Event()
        failure: list[BaseException] = []
        self._thread = threading.Thread(target=self._wall_loop, args=(ready, failure), daemon=True, name="sim")
        self._thread.start()
        ready.wait()
        if failure:
            raise failure[0]

    def _make_core(self) -> None:
        self.core = SimCore(self.world, self._cfg, self._start)
        k = self.core.intrinsics
        self._intr = k.msg()
        if self.params.prior_places and self.core.odo is not None:
            self.core.odo.prior = ck.load_places(self.params.prior_places, self._world_id)
            self.log.info("sim: %d places of an earlier run to relocalise against (%s)", len(self.core.odo.prior),
                          self.params.prior_places)
        if self._checkpoint is None:
            return
        try:
            state = ck.load(self._checkpoint, self._world_id)
        except ck.CheckpointError as e:
            self.log.warning("%s", e)
            return
        if state is not None:  # a restart: go on where the previous process was
            ck.restore(self.core, state)
            # how far the pace source got while this sim was down is unknown (its newest stamp
            # may be lost with the old process, and it may wait for a tick of this very clock):
            # run free until it speaks again
            self._pace_ns = state.get("pace_ns")
            self._pace_lost = self.params.pace_lead_s > 0
            self._checkpoint_ns = self.core.t_ns
            self.log.info("restored from checkpoint %s: %s", self._checkpoint, ck.describe(state))

    def _save_checkpoint(self, now_ns: int) -> None:
        if self._checkpoint is None or now_ns - self._checkpoint_ns < self.params.checkpoint_every_s * 1e9:
            return
        self._checkpoint_ns = now_ns
        with self._paced:
            pace = self._pace_ns
        try:
            with self._lock:
                state = ck.capture(self.core, self._world_id, pace)
            ck.save(self._checkpoint, state)
        except OSError as e:  # a full disk must not stop the robot's world
            self.log.warning("sim checkpoint %s not written: %s", self._checkpoint, e)

    def on_input(self, name: str, msg) -> None:
        if name == "cmd_vel":
            with self._lock:
                if self.core is not None:
                    self.core.set_cmd(msg.v, msg.w)
        elif name == "tick" and self.params.drive == "tick":
            self._round()
        elif name == "pace":
            with self._paced:
                stamp = int(msg.header.stamp)
                self._pace_ns = stamp if self._pace_ns is None else max(self._pace_ns, stamp)
                self._pace_wall = time.monotonic()
                if self._pace_lost:
                    self.log.info("pace input back: sim time waits for it again")
                self._pace_lost = False
                self._paced.notify_all()

    def _wait_for_pace(self) -> None:
        """Block the next round while sim time is ``pace_lead_s`` ahead of the paced input."""
        p = self.params
        if p.pace_lead_s <= 0 or self.core is None or self._pace_lost:
            return
        lead_ns = int(p.pace_lead_s * 1e9)
        t0 = time.monotonic()
        last_resend = 0.0
        with self._paced:
            while not self._stop.is_set() and not self.ctx.stopping():
                ahead = self.core.t_ns - (self._pace_ns if self._pace_ns is not None else 0)
                if ahead <= lead_ns:
                    break
                if time.monotonic() - self._pace_wall > p.pace_timeout_s:
                    self.log.warning("pace input silent for %.0f s: running on without it", p.pace_timeout_s)
                    self._pace_lost = True
                    break
                silent = time.monotonic() - max(self._pace_wall, last_resend)
                if p.pace_resend_s > 0 and self._last_rgbd is not None and silent > p.pace_resend_s:
                    # the pace source (the mapper) may have restarted and lost the frames it was to
                    # map: without a frame it never speaks, and sim time never goes on
                    last_resend = time.monotonic()
                    self.frames_resent += 1
                    self.log.info("pace input silent for %.0f s: sending the newest camera frame again", silent)
                    self.send("rgbd", self._last_rgbd)
                self._paced.wait(0.05)
        self.pace_waits_s += time.monotonic() - t0

    # ---- rounds of sim time
    def _round(self) -> None:
        self._acc += self._steps_per_round
        n = int(math.floor(self._acc + 1e-9))
        self._acc -= n
        with self._lock:
            out = self.core.advance(n)
            now = self.core.t_ns
        self._publish(out, now)
        self._save_checkpoint(now)
        if self.params.max_sim_s > 0 and now >= self.params.max_sim_s * 1e9:
            self.log.info("sim reached max_sim_s=%.1f s; stopping", self.params.max_sim_s)
            self._stop.set()
            self.ctx.request_stop(0)

    def _wall_loop(self, ready: threading.Event, failure: list) -> None:
        try:
            self._make_core()
        except BaseException as e:  # reported by setup on the operator's thread
            failure.append(e)
            ready.set()
            return
        ready.set()
        period = 1.0 / self.params.tick_hz
        deadline = time.monotonic()
        try:
            while not self._stop.is_set() and not self.ctx.stopping():
                waited = time.monotonic()
                self._wait_for_pace()
                deadline += time.monotonic() - waited     # a paused sim owes no rounds
                self._round()
                deadline += period
                slack = deadline - time.monotonic()
                if slack > 0:
                    self._stop.wait(slack)
                else:
                    deadline = time.monotonic()   # behind: let sim time slow down, don't burst
        except Exception:
            self.log.exception("sim loop failed")
            self.ctx.request_stop(1)
        finally:
            self._close_core()

    def _close_core(self) -> None:
        with self._lock:
            core, self.core = self.core, None
        if core is None:
            return
        try:
            if core.odo is not None and self.params.save_places:
                ck.save_places(self.params.save_places, core.odo.places, self._world_id)
                self.log.info("sim: %d places written to %s", len(core.odo.places), self.params.save_places)
        finally:
            core.close()              # the renderer's GL context goes even when the places cannot be written

    def _publish(self, out, now_ns: int) -> None:
        for o in out.odom:
            self.send("odom", Odometry(
                header=self.ctx.header("world", o.stamp_ns),
                pose=Pose(t=[o.x, o.y, 0.0], q=yaw_quat(o.theta)), x=o.x, y=o.y, theta=o.theta, v=o.v, w=o.w,
                true_x=o.true_x, true_y=o.true_y, true_theta=o.true_theta))
        for c in out.collisions:
            self.send("collisions", Collisions(header=self.ctx.header("world", c.stamp_ns), count=c.count,
                                               x=c.x, y=c.y, what=c.what))
            self.log.warning("collision #%d with %s at (%.2f, %.2f)", c.count, c.what, c.x, c.y)
        for c in out.corrections:
            delta = Pose(t=[c.dx, c.dy, 0.0], q=yaw_quat(c.dtheta))
            self.send("pose_correction", PoseCorrection(header=self.ctx.header("world", c.stamp_ns),
                                                        since_stamp=c.since_ns, delta=delta))
        labels = self.params.labels
        for f in out.frames:
            fr = f.frame
            self._last_rgbd = RGBD(
                header=self.ctx.header("camera", f.stamp_ns),
                rgb=NDArray.of(fr.rgb), depth=NDArray.of(fr.depth), intrinsics=self._intr,
                pose=Pose(t=[float(v) for v in f.t_wc], q=matrix_to_quat(f.R_wc)),
                labels=NDArray.of(fr.labels) if labels else None,
                instances=NDArray.of(fr.instances) if labels else None,
                classes=self._classes if labels else [])
            self.send("rgbd", self._last_rgbd)
        self.send("clock", Clock(header=self.ctx.header("sim", now_ns)))

    def teardown(self) -> None:
        stop = getattr(self, "_stop", None)
        if stop is not None:
            stop.set()
        thread = getattr(self, "_thread", None)
        if thread is not None:
            thread.join(timeout=10.0)
        if getattr(self, "core", None) is not None:
            self._close_core()
