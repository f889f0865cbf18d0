"""When a receiver adopts a new boot id of a neighbour (the boot rule against spoofing).

A receiver adopts the first boot it hears from a sender, and a different one only once the
adopted boot has been silent on both channels for ``silence`` s (``lost_after``); until then
the other boot is a BOOT_CONFLICT. Why, and its limits: ``docs/protocol.md``, "Boots".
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
