"""The driver operator: ``cmd_in`` from a planner, ``estop``, a ``tick`` timer -> ``cmd_vel``.

Wire ``tick`` to a timer (``timer/hz/20``); every tick publishes one limited ``cmd_vel``,
which is what the sim (or a real base's bridge) consumes. Time is the graph clock, so in a
sim graph the watchdog counts sim seconds.
"""
from __future__ import annotations

from atlas_flow.messages import Tick
from atlas_flow.operator import Operator
from operators.msgs import EStop, Twist

from .core import DriverCore, Limits, TwistAdapter


class Driver(Operator):
    class Params(Limits, frozen=True, forbid_unknown_fields=True):
        """The limits and the watchdog (:class:`~operators.driver.core.Limits`); nothing of its own."""

    inputs = {"cmd_in": Twist, "estop": EStop, "tick": Tick}
    outputs = {"cmd_vel": Twist}

    def setup(self) -> None:
        p = self.params
        self.core = DriverCore(p)
        self.adapter = TwistAdapter(lambda v, w: self.send("cmd_vel", Twist(header=self.ctx.header(), v=v, w=w)))
        self._last_reason = ""

    def on_input(self, name: str, msg) -> None:
        now = self.ctx.now()
        if name == "cmd_in":
            self.core.command(msg.v, msg.w, now)
        elif name == "estop":
            if msg.engaged != self.core.estopped:
                (self.log.warning if msg.engaged else self.log.info)(
                    "e-stop %s%s", "engaged" if msg.engaged else "released", f": {msg.reason}" if msg.reason else "")
            self.core.set_estop(msg.engaged, msg.reason)
            if msg.engaged:
                self.adapter.send(0.0, 0.0)
        elif name == "tick":
            out = self.core.update(now)
            if out.reason != self._last_reason and out.reason == "watchdog":
                self.log.warning("no command for %.2f s: stopping the base", self.core.limits.timeout_s)
            self._last_reason = out.reason
            self.adapter.send(out.v, out.w)
