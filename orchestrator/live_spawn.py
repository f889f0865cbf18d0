"""The spawn and ready phase of a live run: each vehicle's command line, its process (exec
through :class:`orchestrator.supervisor.Supervisor`, never fork after the session exists), the
command lines of external vehicles announced to be run by hand
(:class:`orchestrator.live_external.ExternalVehicles`), and the wait until every vehicle's
liveliness token is up.

A restarted vehicle gets ``--epoch`` (a start long past: not awaited, not judged) and
``--initial-state`` / ``--initial-step`` from its last telemetry row. ``FLEET_TEST_IGNORE_SIGTERM``
(tests of the shutdown escalation only): a comma-separated list of vehicle ids spawned with
``--ignore-sigterm``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable

from bus.credentials import vehicle_file
from orchestrator.fleet_state import ProcessState
from orchestrator.live_context import LiveError, RunContext
from orchestrator.live_external import ExternalVehicles
from orchestrator.live_intake import LiveIntake
from orchestrator.live_security import Connection
from orchestrator.supervisor import ProcessSpec

READY_TIMEOUT_S = 60.0
STUBBORN_ENV = "FLEET_TEST_IGNORE_SIGTERM"  # tests only: vehicle ids spawned --ignore-sigterm

Resume = tuple[int, tuple[float, ...]]  # (step, state) a restarted vehicle starts from


class VehicleLauncher:
    """Starts the vehicles of one run and waits for them (see the module docstring)."""

    def __init__(self, ctx: RunContext, connection: Connection, external: ExternalVehicles) -> None:
        self.ctx = ctx
        self.connection = connection
        self.external = external
        self._stubborn = {
            int(v) for v in os.environ.get(STUBBORN_ENV, "").split(",") if v.strip().isdigit()
        }

    def argv(
        self, vid: int, *, epoch: float | None = None, resume: Resume | None = None
    ) -> list[str]:
        """The command line of vehicle ``vid`` (spawned: with ``--parent-pid``); a restart
        passes the run's ``epoch`` and the ``resume`` point."""
        ctx, opts = self.ctx, self.ctx.opts
        argv = [
            sys.executable,
            "-m",
            "agents",
            str(opts.scenario_path),
            "--vehicle",
            str(vid),
            "--namespace",
            ctx.keys.namespace,
            "--run-id",
            ctx.run_id,
            "--algorithm",
            ctx.scenario.algorithm.value,
            "--speed",
            repr(opts.speed),
            "--stagger",
            repr(opts.stagger),
        ]
        if vid not in ctx.external:  # (an external vehicle computes its set-up itself)
            argv += ["--parent-pid", str(os.getpid())]
            if ctx.setup_file is not None:
                argv += ["--setup", str(ctx.setup_file)]
        for ep in self.connection.endpoints:
            argv += ["--connect", ep]
        secrets = self.connection.secrets
        if secrets is not None:  # (an external vehicle's file may be on its machine only)
            path = secrets.vehicle_files.get(vid, secrets.folder / vehicle_file(vid))
            argv += ["--credentials", str(path)]
        if opts.tls is not None and opts.tls.ca is not None:
            argv += ["--tls-ca", str(opts.tls.ca)]
        if opts.allow_remote:
            argv.append("--allow-remote")
        if epoch is not None:
            argv += ["--epoch", repr(epoch)]
        if resume is not None:
            step, x = resume
            argv += ["--initial-state", *(repr(v) for v in x), "--initial-step", str(step)]
        if vid in self._stubborn:
            argv.append("--ignore-sigterm")
        return argv

    def spawn(self, vid: int, *, epoch: float | None = None, resume: Resume | None = None) -> None:
        """Start vehicle ``vid``'s process and rewrite the pid file."""
        argv = self.argv(vid, epoch=epoch, resume=resume)
        supervisor = self.ctx.supervisor
        supervisor.spawn(vid, ProcessSpec(f"vehicle-{vid}", argv))
        pid_file = self.ctx.opts.pid_file
        if pid_file is not None:
            pids = {"orchestrator": os.getpid(), "vehicles": supervisor.running()}
            tmp = pid_file.with_suffix(".tmp")
            tmp.write_text(json.dumps(pids, sort_keys=True) + "\n")
            os.replace(tmp, pid_file)  # readers never see a half-written file

    def spawn_fleet(self, stopping: Callable[[], bool]) -> None:
        """Spawn every vehicle that is not external, in id order, until ``stopping()``; then
        announce the external vehicles' command lines."""
        ctx = self.ctx
        for vid in ctx.scenario.vehicle_ids:
            if stopping():
                break
            if vid not in ctx.external:
                self.spawn(vid)
            ctx.state.set_process(vid, ProcessState.STARTING, -1.0)
        if not stopping():
            self._announce_external()

    def _announce_external(self) -> None:
        """Announce the command line of each external vehicle (to be run by hand, elsewhere):
        printed and written to the run folder."""
        if not self.ctx.external:
            return
        self.external.announce({vid: self.argv(vid) for vid in self.ctx.external})
        for vid in sorted(self.ctx.external):
            self.ctx.state.log(-1.0, "process", f"vehicle {vid}: external, waiting for it")

    def wait_ready(self, intake: LiveIntake, stopping: Callable[[], bool]) -> None:
        """Return once every vehicle's liveliness token is up (or ``stopping()``); LiveError
        after READY_TIMEOUT_S or when a spawned vehicle exits meanwhile."""
        ctx = self.ctx
        ready: set[int] = set()
        deadline = time.monotonic() + READY_TIMEOUT_S
        want = set(ctx.scenario.vehicle_ids)
        while ready != want:
            if stopping():
                return
            if time.monotonic() > deadline:
                late = sorted(want - ready)
                hand = sorted(ctx.external.intersection(late))
                note = f" (started by hand: {hand})" if hand else ""
                raise LiveError(f"vehicles not ready after {READY_TIMEOUT_S:g} s: {late}{note}")
            for ev in ctx.supervisor.poll():
                raise LiveError(
                    f"vehicle {ev.key} exited during start-up with code "
                    f"{ev.returncode}; log: {ctx.supervisor.log_path(ev.key)}"
                )
            changes = intake.take_alive()
            if not changes:
                time.sleep(0.05)
            for vid, alive in changes:
                if alive and vid in want:
                    ready.add(vid)
                    if vid in ctx.external:
                        self.external.join(vid)
                    ctx.state.set_process(vid, ProcessState.RUNNING, -1.0)
            intake.note_foreign()
