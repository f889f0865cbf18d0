"""Which controller a vehicle runs: the paper's Algorithm 1, Algorithm 2 as written, or the
project's strengthened Algorithm 2."""

from __future__ import annotations

from enum import StrEnum


class Algorithm(StrEnum):
    """Which controller the vehicles run."""

    NAIVE = "naive"  # paper Algorithm 1: plain distributed MPC, no fault handling
    PAPER = "paper"  # paper Algorithm 2 exactly as written: constant d*mu tubes, no strengthening
    RECONFIGURABLE = "reconfigurable"  # paper Algorithm 2: fault detection + tube reconfiguration
