""" "Did you mean" for unknown keys (agents/scenario/suggest.py): every known key of every table,
misspelt by one edit (a letter dropped, added, changed, or two swapped), is suggested, first
whenever no other key of the table is one edit from the misspelling; through the loader, in
every table of a real file, the misspelt key is named with its suggestion and its key is not
reported missing as well."""

from __future__ import annotations

import string
import tomllib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.scenario import ScenarioError, parse_scenario
from agents.scenario.key_sets import all_key_sets, key_set
from agents.scenario.suggest import close_keys, did_you_mean, edits

SCENARIOS = Path(__file__).resolve().parents[3] / "scenarios"
LETTERS = string.ascii_lowercase + string.digits + "_-"
KEYS = [(keys.name, key) for keys in all_key_sets() for key in keys.names]


def one_edit(key: str, kind: str, at: int, letter: str) -> str:
    at %= len(key) + (kind == "add")
    if kind == "drop":
        return key[:at] + key[at + 1 :]
    if kind == "add":
        return key[:at] + letter + key[at:]
    if kind == "change":
        return key[:at] + letter + key[at + 1 :]
    at = min(at, len(key) - 2)  # swap: needs two letters
    return key[:at] + key[at + 1] + key[at] + key[at + 2 :] if at >= 0 else key


def check_suggested(table: str, key: str, typo: str) -> None:
    names = key_set(table).names
    if typo in names or not typo:
        return  # another key of the table (u_max -> v_max), or nothing left
    found = close_keys(typo, names)
    assert key in found, (table, key, typo, found)
    if [name for name in names if edits(typo, name) <= 1] == [key]:
        assert found[0] == key, (table, key, typo, found)


@pytest.mark.parametrize(("table", "key"), KEYS, ids=[f"{t or 'top'}.{k}" for t, k in KEYS])
def test_every_key_dropped_or_swapped_letter_is_suggested(table: str, key: str) -> None:
    for at in range(len(key)):
        check_suggested(table, key, one_edit(key, "drop", at, ""))
        check_suggested(table, key, one_edit(key, "swap", at, ""))


@settings(max_examples=600, deadline=None)
@given(
    st.sampled_from(KEYS),
    st.sampled_from(["add", "change"]),
    st.integers(0, 40),
    st.sampled_from(LETTERS),
)
def test_every_key_with_a_letter_added_or_changed_is_suggested(
    table_key: tuple[str, str], kind: str, at: int, letter: str
) -> None:
    table, key = table_key
    check_suggested(table, key, one_edit(key, kind, at, letter))


def test_examples() -> None:
    assert did_you_mean("saftey", key_set("").names) == "did you mean 'safety'?"
    assert did_you_mean("d_mn", key_set("safety").names) == "did you mean 'd_min'?"
    assert did_you_mean("rotation", key_set("formations[]").names) == "did you mean 'rotate'?"
    assert did_you_mean("colour", key_set("").names) == ""
    assert did_you_mean(3, key_set("").names) == ""
    assert edits("kitten", "sitting") == 3 and edits("ab", "ba") == 1 and edits("", "ab") == 2


# ---- through the loader: every table of a real file -------------------------------------------


def shipped(name: str) -> dict[str, Any]:
    return tomllib.loads((SCENARIOS / name).read_text(encoding="utf-8"))


def base_with(table: str, key: str) -> tuple[dict[str, Any], dict[str, Any], str]:
    """A valid file, the entry of ``table`` in it that gives the most keys, and its dotted
    path: the paper's triangle with a relative formation and a degrade fault, or the campaign
    files."""
    if table.startswith("campaign"):
        data = shipped(
            "campaign_triangle.toml" if table == "campaign" else "campaign_families.toml"
        )
        entry = data["campaign"] if table == "campaign" else data["campaign"]["families"]
        return data, entry, table
    data = shipped("paper_triangle.toml")
    data["formations"][1] = {
        "at": 2.0,
        "from": 0,
        "rotate": 0.0,
        "scale": 0.5,
        "translate": [0.0, 0.0],
        "permute": {"1": 1},
    }
    data["faults"][0] = {
        "at": 1.0,
        "vehicle": 2,
        "channel": "fast",
        "action": "degrade",
        **{"latency": 0.1, "loss": 0.1, "duplicate": 0.1, "reorder": 0.1},
    }
    if table == "":
        return data, data, ""
    if not table.endswith("[]"):
        return data, data[table], table
    name = table.removesuffix("[]")
    index = 1 if table == "formations[]" and key not in ("slots",) else 0
    return data, data[name][index], f"{name}[{index}]"


BASES = [(keys.name, keys.names[-1]) for keys in all_key_sets()] + [("formations[]", "slots")]


@pytest.mark.parametrize(("table", "key"), BASES)
def test_the_files_misspelt_load_as_they_are(table: str, key: str) -> None:
    data, _, _ = base_with(table, key)
    assert parse_scenario(data).name


@settings(max_examples=300, deadline=None)
@given(
    st.sampled_from(KEYS),
    st.sampled_from(["drop", "add", "change", "swap"]),
    st.integers(0, 40),
    st.sampled_from(LETTERS),
)
def test_a_misspelt_key_in_a_file_is_named_with_its_suggestion(
    table_key: tuple[str, str], kind: str, at: int, letter: str
) -> None:
    table, key = table_key
    typo = one_edit(key, kind, at, letter)
    names = key_set(table).names
    if typo in names or not typo:
        return
    data, entry, prefix = base_with(table, key)
    entry[typo] = entry.pop(key) if key in entry else 1.0
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, "x.toml")
    errors = dict(info.value.errors)
    where = f"{prefix}.{typo}" if prefix else typo
    assert where in errors, str(info.value)
    assert f"'{key}'" in errors[where].split(" (expected one of")[0], errors[where]
    if [name for name in names if edits(typo, name) <= 1] == [key]:
        missing = f"{prefix}.{key}" if prefix else key
        assert missing not in errors, str(info.value)  # its misspelling says it all
