"""The limits the scenario loader enforces (``scenarios/README.md``, "Limits"): they keep every
number within a physical bound and the memory of a run bounded, so a file that loads can be
flown. Units: s, m, m/s, m/s^2.
"""

from __future__ import annotations

__all__ = [
    "MAX_ACCEL",
    "MAX_COLLISION_ROWS",
    "MAX_COORD",
    "MAX_DAMPING",
    "MAX_DT",
    "MAX_D_MIN",
    "MAX_FAULTS",
    "MAX_FILE_BYTES",
    "MAX_FORMATIONS",
    "MAX_NAME_LENGTH",
    "MAX_SEED",
    "MAX_STEPS",
    "MAX_TIME",
    "MAX_VEHICLES",
    "MAX_VEHICLE_ID",
    "MAX_VEHICLE_STEPS",
    "MAX_VELOCITY",
    "MAX_WEIGHT",
    "MIN_ACCEL",
    "MIN_DT",
    "MIN_D_MIN",
    "MIN_INPUT_WEIGHT",
    "MIN_VELOCITY",
    "SPACING_TOL",
]

# ---- size of a run ------------------------------------------------------------------------------

MAX_FILE_BYTES = 4 * 1024 * 1024
"""Bytes: the largest scenario file read (the shipped ones are a few kB)."""

MAX_VEHICLES = 64
"""Vehicles in one scenario (a live run spawns one process per vehicle)."""

MAX_STEPS = 100_000
"""Control steps in one run, ``round(duration / dt)`` (the simulator keeps every step's state)."""

MAX_VEHICLE_STEPS = 500_000
"""Vehicles times steps: one telemetry row each (about 2 kB), so a run's record stays < ~1 GB."""

MAX_COLLISION_ROWS = 100_000
"""``2 * links * horizon``: collision rows of all vehicles' QPs together (a few kB of solver
memory each)."""

MAX_FORMATIONS = 1_000
"""Entries of ``[[formations]]``."""

MAX_FAULTS = 10_000
"""Entries of ``[[faults]]``."""

# ---- physical bounds ----------------------------------------------------------------------------

MIN_DT = 1e-3
"""s: the shortest control step (1 kHz)."""

MAX_DT = 10.0
"""s: the longest control step."""

MAX_TIME = 1e6
"""s: the longest duration, timeout, latency or jitter (about 11.6 days)."""

MAX_COORD = 1e6
"""m: the largest absolute coordinate of a position or slot offset (1000 km)."""

MIN_VELOCITY = 1e-3
"""m/s: the smallest ``vehicle.v_max``."""

MAX_VELOCITY = 1e3
"""m/s: the largest ``vehicle.v_max`` (about Mach 3); every velocity stays within ``v_max``."""

MIN_ACCEL = 1e-3
"""m/s^2: the smallest ``vehicle.u_max`` and ``reconfiguration.mu``."""

MAX_ACCEL = 1e3
"""m/s^2: the largest ``vehicle.u_max`` and ``reconfiguration.mu`` (about 100 g)."""

MAX_DAMPING = 1e3
"""1/s: the largest ``vehicle.damping`` (a velocity time constant of 1 ms)."""

MIN_D_MIN = 1e-3
"""m: the smallest ``safety.d_min``."""

MAX_D_MIN = 1e4
"""m: the largest ``safety.d_min``."""

MAX_WEIGHT = 1e9
"""The largest MPC cost weight (the QP's conditioning: at 1e20 the solver fails)."""

MIN_INPUT_WEIGHT = 1e-9
"""The smallest input weight ``weights.r`` (it must stay > 0: the QP is strictly convex)."""

# ---- identifiers --------------------------------------------------------------------------------

MAX_VEHICLE_ID = 2**31 - 1
"""The largest vehicle id. The bus carries integers up to 2^53 (``bus.codec.MAX_INT``); the
simulator numbers a vehicle's boots ``1000 * n + id``, so ids stay far below that."""

MAX_SEED = 2**63 - 1
"""The largest ``seed`` (the largest TOML integer)."""

MAX_NAME_LENGTH = 100
"""Characters of ``name`` (one path component of the result folders)."""

# ---- tolerances ---------------------------------------------------------------------------------

SPACING_TOL = 1e-6
"""m: tolerance of the checks that commanded slots keep ``safety.d_min`` (exactly ``d_min`` is
accepted; only rounding below it is forgiven: 1 um, the controller's row margin over ``d_min``,
so a campaign's most shrunk formation and every run it draws pass the same check)."""
