"""The flight of a live run: the start broadcast, then the main loop until the scenario ends.

The start epoch goes out :data:`START_LEAD_S` wall s ahead of step 0 and is repeated every
:data:`START_REPEAT_S` (for late joiners: restarted vehicles, and lost start messages). Every
tick (20 ms) the loop drains the intake, plays the fault script's due actions, records the
vehicle processes that exited and calls the UI's tick. It ends once the scenario's duration has
passed and every running vehicle reported its last step (or 2 s later), and at the latest
5 s (of the shared axis; wall s when slower than real time) after the duration.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from bus.codec import encode
from bus.messages import StartMsg
from bus.zenoh_transport import ZenohTransport
from orchestrator.live_context import RunContext
from orchestrator.live_end import LiveEnds
from orchestrator.live_faults import FaultInjector
from orchestrator.live_intake import LiveIntake

START_LEAD_S = 1.0  # wall s between the start broadcast and step 0
START_REPEAT_S = 0.5  # wall s between two start broadcasts
TICK_S = 0.02  # wall s between two rounds of the main loop
LAST_ROWS_WAIT_S = 2.0  # wall s to wait for the last rows once the duration has passed


class Flight:
    """Flies one run from the start broadcast to its end (see the module docstring)."""

    def __init__(
        self,
        ctx: RunContext,
        transport: ZenohTransport,
        intake: LiveIntake,
        faults: FaultInjector,
        ends: LiveEnds,
    ) -> None:
        self.ctx = ctx
        self.transport = transport
        self.intake = intake
        self.faults = faults
        self.ends = ends
        self._start_msg = b""
        self._last_start_pub = 0.0  # monotonic s

    def start(self) -> None:
        """Set the epoch and broadcast it to the vehicles."""
        ctx = self.ctx
        ctx.clock.epoch = time.time() + START_LEAD_S
        self._start_msg = encode(StartMsg(ctx.clock.epoch, ctx.run_id))
        self.transport.publish(ctx.keys.ctl("start"), self._start_msg)
        self._last_start_pub = time.monotonic()
        n = len(ctx.scenario.vehicle_ids)
        ctx.state.log(ctx.now(), "start", f"start epoch broadcast to {n} vehicles: step 0 at t=0")

    def fly(self, stopping: Callable[[], bool], tick: Callable[[], None]) -> None:
        """The main loop, until the scenario ends or ``stopping()``; ``tick`` after each round."""
        ctx = self.ctx
        sc = ctx.scenario
        last_step = sc.steps - 1
        done_at: float | None = None
        while not stopping():
            t = ctx.now()
            self.intake.drain()
            if time.monotonic() - self._last_start_pub > START_REPEAT_S:
                self.transport.publish(ctx.keys.ctl("start"), self._start_msg)
                self._last_start_pub = time.monotonic()
            self.faults.play_due(t)
            for ex in ctx.supervisor.poll():
                self.ends.on_exit(ex.key, ex.returncode, ctx.now(), ex.pid)
            tick()
            finished = all(
                ctx.last_step(v) >= last_step or not ctx.running(v) for v in sc.vehicle_ids
            )
            if t > sc.timing.duration and (finished or done_at is not None):
                done_at = done_at or time.monotonic()
                if finished or time.monotonic() - done_at > LAST_ROWS_WAIT_S:
                    break
            if t > sc.timing.duration + 5.0 * max(1.0, 1.0 / ctx.opts.speed):
                break  # never hang on a vehicle that stopped reporting
            time.sleep(TICK_S)
