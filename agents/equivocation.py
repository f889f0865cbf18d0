"""Equivocation: two different plans under one sender's ``(boot, seq)`` or ``(boot, step)``.

An honest sender publishes one plan per step it runs, the same bytes on both channels, with a
seq one larger than its previous one: within a boot every seq and every step names exactly one
plan. A second, different plan under the same name can only be a forgery (or a broken
sender). Without this rule a forger that publishes ``(step n + 1, seq q + 1)`` under a live
vehicle's boot as soon as it sees that vehicle's plan ``(n, q)`` is accepted first, and the real
plan ``(n + 1, q + 1)`` is then rejected as a duplicate: the forger steers what the neighbours
predict.

:class:`EquivocationLog` remembers a fingerprint of each plan heard per sender, under both
names, for the last :data:`EQUIVOCATION_WINDOW` names; a plan whose name is known with another
fingerprint is an equivocation, and both names are then *poisoned*: every later copy of either
version is refused too. The receiver (:class:`agents.vehicle.VehicleNode`) drops the held plans
of those names and treats the sender as faulty (its tube applies) until a recovery hold of
clean fast plans has passed (:meth:`agents.fault_detector.FaultDetector.distrust`).

Limits, stated: without authentication nobody can tell which of the two is the real plan, nor
see a forgery whose real twin has not arrived yet: a forged plan is used until the real plan of
that step shows it up (normally within the step, on the fast channel). A forger can therefore
always make a vehicle look faulty to its neighbours (safe: the tube is conservative), and can
steer them for as long as it keeps the real plans from arriving. Transport security (``fleet
live --secure``: each vehicle may publish only on its own keys) is the defence against both.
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
