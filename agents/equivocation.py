"""Equivocation: two different plans under one sender's ``(boot, seq)`` or ``(boot, step)``.

:class:`EquivocationLog` keeps a fingerprint per plan name for the last
:data:`EQUIVOCATION_WINDOW` names of each sender; a name heard with two fingerprints poisons
both. Why, what the receiver does then and the limits: ``docs/protocol.md``, "Equivocation".
"""

from __future__ import annotations

from dataclasses import dataclass, field

from bus.messages import PlanMsg

__all__ = ["EQUIVOCATION_WINDOW", "EquivocationLog", "fingerprint"]

EQUIVOCATION_WINDOW = 128
"""Names remembered per sender (two per plan: more than 64 plans, beyond the receive window)."""

_POISONED = None  # the fingerprint of a name under which two different plans were heard


def fingerprint(msg: PlanMsg) -> int:
    """A hash of everything a plan says (Python's keyed hash of its fields: a forger cannot
    aim at a collision without the receiving process's hash key)."""
    return hash(
        (
            msg.step,
            msg.seq,
            msg.sent_at,
            msg.mode,
            msg.rate_limited,
            msg.degraded,
            msg.states.tobytes(),
            msg.inputs.tobytes(),
        )
    )


_Name = tuple[str, int, int]  # ("q", boot, seq) or ("n", boot, step)


@dataclass
class EquivocationLog:
    """Fingerprints of the plans heard from each sender, by ``(boot, seq)`` and ``(boot, step)``."""

    window: int = EQUIVOCATION_WINDOW
    events: int = 0  # equivocations found (each new conflict once)
    _seen: dict[int, dict[_Name, int | None]] = field(default_factory=dict)

    def check(self, sender: int, msg: PlanMsg) -> bool:
        """Record ``msg`` from ``sender``; True when it equivocates (a name of it was heard with
        another plan, or is already poisoned), and then both its names are poisoned."""
        seen = self._seen.setdefault(sender, {})
        names: tuple[_Name, _Name] = (("q", msg.boot, msg.seq), ("n", msg.boot, msg.step))
        fp = fingerprint(msg)
        conflict = False
        fresh = False
        for name in names:
            if name in seen:
                known = seen[name]
                if known is _POISONED or known != fp:
                    conflict = True
                    fresh = fresh or known is not _POISONED
        if conflict:
            if fresh:
                self.events += 1
            for name in names:
                seen.pop(name, None)  # re-inserted last: the newest stays longest
                seen[name] = _POISONED
        else:
            for name in names:
                seen.setdefault(name, fp)
        while len(seen) > self.window:
            del seen[next(iter(seen))]
        return conflict
