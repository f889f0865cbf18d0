"""How the vehicles of a live run end: exits during the run and the orderly stop at its end.

Every exit of a vehicle process during the run is logged at once and recorded in
:attr:`LiveEnds.exits` (time, pid, return code, signal, last step) and ``events.jsonl``, apart
from the normal ends (:attr:`LiveEnds.ends`): a vehicle that flew to the last step and left
with code 0, and each vehicle at the stop. The stop: a stop command on the bus first, then
SIGTERM, then SIGKILL (:meth:`orchestrator.supervisor.Supervisor.stop_all`); external vehicles,
told to stop, are waited for until their liveliness tokens go ("left") or the grace period
ends ("still announced").
"""

from __future__ import annotations

import time
from collections.abc import Callable

from bus.codec import encode
from bus.messages import StopMsg
from bus.zenoh_transport import ZenohTransport
from orchestrator.fleet_state import ProcessState
from orchestrator.live_context import RunContext
from orchestrator.live_faults import FaultInjector
from orchestrator.live_intake import LiveIntake
from orchestrator.supervisor import StopReport

TERM_GRACE_S = 2.0  # s between SIGTERM and SIGKILL at the stop


class LiveEnds:
    """The exits and ends of one run's vehicles (see the module docstring)."""

    def __init__(self, ctx: RunContext) -> None:
        self.ctx = ctx
        self.exits: list[dict[str, object]] = []  # vehicle exits during the run (not normal)
        self.ends: list[dict[str, object]] = []  # normal ends: after the last step, or stopped
        self.stop_report: StopReport | None = None

    def on_exit(self, vid: int, code: int | None, t: float, pid: int | None = None) -> None:
        """Vehicle ``vid``'s process ended at ``t`` (s) with return ``code`` (< 0: signal)."""
        ctx = self.ctx
        killed = code is not None and code < 0
        state = ProcessState.KILLED if killed else ProcessState.EXITED
        detail = f"signal {-code}" if killed and code is not None else f"code {code}"
        ctx.state.set_process(vid, state, t, detail)
        ctx.state.log(t, "process", f"vehicle {vid} process ended ({detail})")
        last = ctx.last_step(vid)
        entry: dict[str, object] = {
            "t": round(t, 6),
            "vehicle": vid,
            "pid": pid,
            "returncode": code,
            "signal": -code if killed and code is not None else None,
            "last_step": last,
        }
        if code == 0 and last >= ctx.scenario.steps - 1:
            self.ends.append({**entry, "ending": "finished"})  # flew to the end and left
        else:
            self.exits.append(entry)
            ctx.events.add_exit(entry)

    def shutdown(
        self,
        transport: ZenohTransport | None,
        reason: Callable[[], str],
        faults: FaultInjector | None,
        intake: LiveIntake,
    ) -> None:
        """Stop every vehicle (the stop command carries ``reason()``, asked when it is sent),
        record how each ended and close the session."""
        ctx = self.ctx

        def before_term() -> None:
            if transport is not None and not transport.closed:
                transport.publish(ctx.keys.ctl("stop"), encode(StopMsg(reason(), ctx.run_id)))

        if faults is not None:
            faults.resume_stopped()
        report = ctx.supervisor.stop_all(
            grace=ctx.opts.grace, term_grace=TERM_GRACE_S, before_term=before_term
        )
        self.stop_report = report
        external = self._external_endings(intake, time.monotonic() + ctx.opts.grace)
        t_end = ctx.now()
        for key, outcome in report.outcomes.items():
            self.ends.append(
                {
                    "t": round(t_end, 6),
                    "vehicle": key,
                    "pid": outcome.pid,
                    "returncode": outcome.returncode,
                    "ending": outcome.ending.value,
                }
            )
        for vid, ending in external.items():
            self.ends.append({"t": round(t_end, 6), "vehicle": vid, "pid": None, "ending": ending})
        if transport is not None:
            transport.close()

    def _external_endings(self, intake: LiveIntake, deadline: float) -> dict[int, str]:
        """Wait until ``deadline`` (monotonic s) for the external vehicles, told to stop, to
        withdraw their tokens; per vehicle "left" (gone) or "still announced"."""
        ctx = self.ctx
        while ctx.external & ctx.present and time.monotonic() < deadline:
            intake.take_alive()
            time.sleep(0.02)
        return {
            vid: "still announced" if vid in ctx.present else "left" for vid in sorted(ctx.external)
        }
