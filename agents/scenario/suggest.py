""" "Did you mean" hints for unknown keys: the known keys of the table close to a misspelt one
(:func:`difflib.get_close_matches`; this module and difflib are imported only when a key is
unknown, so loading a valid file costs nothing), fewest edits first (:func:`edits`: a slip of one letter ranks its key first).

Shared by the loader's tables (:mod:`agents.scenario.readers`) and the ``[campaign.families]``
parser (:mod:`agents.scenario.family_spec`); ``tests/agents/scenario/test_scenario_suggest.py``
checks that every known key of every table, misspelt by one edit, is suggested.
"""

from __future__ import annotations

from collections.abc import Iterable

__all__ = ["CUTOFF", "close_keys", "did_you_mean", "edits"]

CUTOFF = 0.6
"""Least :class:`difflib.SequenceMatcher` ratio of a suggestion (difflib's own default); a key
one edit away is suggested too (``ax`` for ``at``: a ratio of 0.5)."""


MOST = 3
"""Suggestions at most."""


def close_keys(key: object, known: Iterable[str]) -> list[str]:
    """The known keys close to ``key``, fewest edits first (none for a key that is not a string or
    too far from all of them)."""
    if not isinstance(key, str) or not key:
        return []
    import difflib

    names = sorted(known)
    found = difflib.get_close_matches(key, names, n=len(names), cutoff=CUTOFF)
    found += [name for name in names if name not in found and edits(key, name) <= 1]
    return sorted(found, key=lambda name: edits(key, name))[:MOST]  # stable: difflib's order


def edits(a: str, b: str) -> int:
    """The optimal-string-alignment distance of ``a`` and ``b``: the fewest insertions,
    deletions, substitutions and swaps of two neighbouring letters from one to the other."""
    before: list[int] = []
    row = list(range(len(b) + 1))
    for i in range(1, len(a) + 1):
        above, row = row, [i, *([0] * len(b))]
        for j in range(1, len(b) + 1):
            cost = a[i - 1] != b[j - 1]
            row[j] = min(above[j] + 1, row[j - 1] + 1, above[j - 1] + cost)
            if i > 1 and j > 1 and a[i - 1] == b[j - 2] and a[i - 2] == b[j - 1]:
                row[j] = min(row[j], before[j - 2] + 1)
        before = above
    return row[len(b)]


def did_you_mean(key: object, known: Iterable[str]) -> str:
    """``"did you mean 'd_min'?"`` (or ``'u_max' or 'v_max'``), ``""`` with no close key."""
    found = close_keys(key, known)
    if not found:
        return ""
    return "did you mean " + " or ".join(repr(k) for k in found) + "?"
