"""When a receiver adopts a new boot id of a neighbour (the boot rule against spoofing).

A plan names its sender's ``boot`` (random per process start). Without a rule, any payload with
the right sender id and an unseen boot would displace the real vehicle: its receiver would
retire the real boot and reject everything the real vehicle sends from then on (OLD_BOOT).

The rule: a receiver adopts the first boot it hears from a sender; afterwards a *different* boot
is adopted only once the adopted one has been silent (no accepted message on either channel)
for at least ``silence`` seconds (the scenario's ``lost_after``: by then the detector declares
the sender lost anyway). Until then the other boot is rejected as BOOT_CONFLICT and changes
nothing (no timer refresh, no seq tracking, no held plan). A restarted vehicle is therefore
adopted at the latest ``silence`` after its old incarnation fell silent (a process restart takes
longer than that in practice); a forger cannot displace a vehicle that is still talking.

Limits, stated: boot and seq are not authentication. Whoever can read the bus can copy a live
boot and forge plausible plans under it; the defence against that is transport security
(``fleet live --secure``: per-vehicle credentials and an access-control list that lets each
vehicle publish only on its own keys). A forger that talks first, or keeps talking after the
real vehicle died, holds the sender id until it has been silent for ``silence``.
"""

from __future__ import annotations

__all__ = ["BOOT_EPS", "boot_conflict"]

BOOT_EPS = 1e-9  # s, tolerance of the silence comparison against float rounding


def boot_conflict(
    adopted: int | None,
    adopted_heard: float | None,
    boot: int,
    now: float,
    silence: float,
) -> bool:
    """True when a message with ``boot`` must be rejected because another boot, ``adopted``,
    was last heard at ``adopted_heard`` less than ``silence`` s before ``now``.

    ``adopted`` None (nothing heard from that sender yet) or equal to ``boot``: no conflict.
    """
    if adopted is None or boot == adopted or adopted_heard is None:
        return False
    return now - adopted_heard < silence - BOOT_EPS
