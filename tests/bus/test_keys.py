from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from bus.keys import (
    MAX_VEHICLE_ID,
    KeyBuilder,
    is_valid_key,
    is_valid_key_expr,
    key_expr_matcher,
    key_expr_matches,
)
from bus.messages import Channel

KB = KeyBuilder("run-1_A")
ids = st.integers(min_value=0, max_value=MAX_VEHICLE_ID)


# -- namespace ---------------------------------------------------------------------------------


@pytest.mark.parametrize("ns", ["a", "Run_1-x", "0", "-", "_"])
def test_valid_namespaces(ns: str) -> None:
    assert KeyBuilder(ns).namespace == ns
    assert KeyBuilder(ns).telemetry(0) == f"fleet/{ns}/telemetry/0"


@pytest.mark.parametrize("ns", ["", "a/b", "a*", "**", "a b", "ü", "a.b", "a$", "a?", "a#", "x\n"])
def test_invalid_namespaces_raise_naming_the_parameter(ns: str) -> None:
    with pytest.raises(ValueError, match="namespace"):
        KeyBuilder(ns)


def test_non_string_namespace_raises() -> None:
    with pytest.raises(ValueError, match="namespace"):
        KeyBuilder(3)  # type: ignore[arg-type]


# -- builders ----------------------------------------------------------------------------------


def test_exact_key_strings() -> None:
    assert KB.plan(3, Channel.FAST) == "fleet/run-1_A/v/3/fast"
    assert KB.plan(12, Channel.SLOW) == "fleet/run-1_A/v/12/slow"
    assert KB.plans(Channel.FAST) == "fleet/run-1_A/v/*/fast"
    assert KB.plans(Channel.SLOW) == "fleet/run-1_A/v/*/slow"
    assert KB.telemetry(0) == "fleet/run-1_A/telemetry/0"
    assert KB.telemetry_all() == "fleet/run-1_A/telemetry/*"
    assert KB.ctl("start") == "fleet/run-1_A/ctl/start"
    assert KB.ctl("stop") == "fleet/run-1_A/ctl/stop"
    assert KB.fault(7) == "fleet/run-1_A/ctl/fault/7"
    assert KB.ctl_all() == "fleet/run-1_A/ctl/**"
    assert KB.everything() == "fleet/run-1_A/**"


@pytest.mark.parametrize("bad", [-1, True, 1.0, "1", MAX_VEHICLE_ID + 1])
def test_bad_vehicle_ids_raise(bad: object) -> None:
    with pytest.raises(ValueError, match="vehicle id"):
        KB.plan(bad, Channel.FAST)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="vehicle id"):
        KB.telemetry(bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="vehicle id"):
        KB.fault(bad)  # type: ignore[arg-type]


def test_numpy_integer_ids_are_accepted() -> None:
    assert KB.plan(np.int64(3), Channel.FAST) == "fleet/run-1_A/v/3/fast"  # type: ignore[arg-type]
    assert KB.telemetry(np.uint8(4)) == "fleet/run-1_A/telemetry/4"  # type: ignore[arg-type]


@pytest.mark.parametrize("bad", ["", "a/b", "*", "**", "st art"])
def test_bad_ctl_names_raise(bad: str) -> None:
    with pytest.raises(ValueError, match="ctl name"):
        KB.ctl(bad)


def test_bad_channel_raises() -> None:
    with pytest.raises(ValueError):
        KB.plan(1, "medium")  # type: ignore[arg-type]


def test_builders_produce_valid_keys_and_expressions() -> None:
    for key in (KB.plan(1, Channel.FAST), KB.telemetry(2), KB.ctl("start"), KB.fault(3)):
        assert is_valid_key(key), key
    for expr in (KB.plans(Channel.SLOW), KB.telemetry_all(), KB.ctl_all()):
        assert is_valid_key_expr(expr), expr
        assert not is_valid_key(expr), expr


def test_wildcards_match_exactly_their_family() -> None:
    assert key_expr_matches(KB.plans(Channel.FAST), KB.plan(5, Channel.FAST))
    assert not key_expr_matches(KB.plans(Channel.FAST), KB.plan(5, Channel.SLOW))
    assert key_expr_matches(KB.plans(Channel.SLOW), KB.plan(5, Channel.SLOW))
    assert key_expr_matches(KB.telemetry_all(), KB.telemetry(9))
    assert not key_expr_matches(KB.telemetry_all(), KB.plan(9, Channel.FAST))
    for key in (KB.ctl("start"), KB.ctl("stop"), KB.fault(4)):
        assert key_expr_matches(KB.ctl_all(), key)
    assert not key_expr_matches(KB.ctl_all(), KB.telemetry(1))
    other = KeyBuilder("other")
    for key in (KB.plan(1, Channel.FAST), KB.telemetry(2), KB.fault(3), KB.alive(4)):
        assert key_expr_matches(KB.everything(), key)
        assert not key_expr_matches(other.everything(), key)
    assert not key_expr_matches(KB.ctl_all(), other.ctl("start"))
    assert not key_expr_matches(KB.plans(Channel.FAST), other.plan(1, Channel.FAST))


# -- parsers -----------------------------------------------------------------------------------


@given(ids, st.sampled_from(list(Channel)))
def test_parse_plan_key_inverts_plan(vehicle: int, channel: Channel) -> None:
    parsed = KB.parse_plan_key(KB.plan(vehicle, channel))
    assert parsed == (vehicle, channel)
    assert isinstance(parsed[1], Channel)


@given(ids)
def test_parse_telemetry_key_inverts_telemetry(vehicle: int) -> None:
    assert KB.parse_telemetry_key(KB.telemetry(vehicle)) == vehicle


@pytest.mark.parametrize(
    "key",
    [
        "",
        "fleet/run-1_A/v/1",
        "fleet/run-1_A/v/1/fast/x",
        "fleet/other/v/1/fast",
        "flee/run-1_A/v/1/fast",
        "fleet/run-1_A/w/1/fast",
        "fleet/run-1_A/v/-1/fast",
        "fleet/run-1_A/v/+1/fast",
        "fleet/run-1_A/v/01/fast",
        "fleet/run-1_A/v/1.0/fast",
        "fleet/run-1_A/v/abc/fast",
        "fleet/run-1_A/v/ 1/fast",
        "fleet/run-1_A/v/\u0661/fast",  # Arabic-Indic digit one
        "fleet/run-1_A/v/*/fast",
        "fleet/run-1_A/v//fast",
        "fleet/run-1_A/v/1/FAST",
        "fleet/run-1_A/v/1/medium",
        f"fleet/run-1_A/v/{MAX_VEHICLE_ID + 1}/fast",
        "fleet/run-1_A/v/" + "9" * 5000 + "/fast",
        "/fleet/run-1_A/v/1/fast",
        "fleet/run-1_A/telemetry/1",
    ],
)
def test_parse_plan_key_rejects(key: str) -> None:
    assert KB.parse_plan_key(key) is None


@pytest.mark.parametrize(
    "key",
    [
        "",
        "fleet/run-1_A/telemetry",
        "fleet/run-1_A/telemetry/1/x",
        "fleet/other/telemetry/1",
        "fleet/run-1_A/telemetry/-3",
        "fleet/run-1_A/telemetry/007",
        "fleet/run-1_A/telemetry/x",
        "fleet/run-1_A/telemetry/*",
        "fleet/run-1_A/v/1/fast",
        "fleet/run-1_A/ctl/fault/1",
    ],
)
def test_parse_telemetry_key_rejects(key: str) -> None:
    assert KB.parse_telemetry_key(key) is None


def test_parse_zero_and_max() -> None:
    assert KB.parse_plan_key("fleet/run-1_A/v/0/slow") == (0, Channel.SLOW)
    assert KB.parse_telemetry_key(f"fleet/run-1_A/telemetry/{MAX_VEHICLE_ID}") == MAX_VEHICLE_ID


# -- key expression matching -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("expr", "key", "expected"),
    [
        ("a/b/c", "a/b/c", True),
        ("a/b/c", "a/b", False),
        ("a/b", "a/b/c", False),
        ("a/b/c", "a/b/d", False),
        ("a/*/c", "a/b/c", True),
        ("a/*/c", "a/c", False),  # * is exactly one chunk
        ("a/*/c", "a/b/b/c", False),
        ("a/*", "a", False),
        ("*", "abc", True),
        ("*", "a/b", False),
        ("a/**", "a", True),  # ** is zero or more chunks
        ("a/**", "a/b", True),
        ("a/**", "a/b/c/d", True),
        ("a/**", "ab", False),
        ("a/**", "b/a", False),
        ("**", "x", True),
        ("**", "x/y/z", True),
        ("a/**/c", "a/c", True),
        ("a/**/c", "a/b/c", True),
        ("a/**/c", "a/b/x/c", True),
        ("a/**/c", "a/b/x/d", False),
        ("a/**/c/*", "a/x/c/c/d", True),
        ("a/**/c/*", "a/c", False),
        ("**/b", "b", True),
        ("**/b", "a/b", True),
        ("**/b", "a/b/c", False),
        ("*/**", "a", True),
        ("*/**", "a/b/c", True),
        ("a/*/**/d", "a/b/d", True),
        ("a/*/**/d", "a/d", False),
        ("a*", "a*", False),
    ],
)
def test_key_expr_matches_table(expr: str, key: str, expected: bool) -> None:
    if "*" in key:
        with pytest.raises(ValueError):
            key_expr_matches(expr, key)
        return
    assert key_expr_matches(expr, key) is expected


@pytest.mark.parametrize("expr", ["", "/a", "a/", "a//b", "a*", "a/***", "a/$*", "a?", "a#b"])
def test_invalid_expressions_raise(expr: str) -> None:
    assert not is_valid_key_expr(expr)
    with pytest.raises(ValueError, match="key expression"):
        key_expr_matches(expr, "a/b")


@pytest.mark.parametrize("key", ["", "/a", "a/", "a//b", "a/*", "a/**", "a$", "a?b", "#"])
def test_invalid_keys_raise(key: str) -> None:
    assert not is_valid_key(key)
    with pytest.raises(ValueError, match="key"):
        key_expr_matches("**", key)


def _reference_match(expr: list[str], key: list[str]) -> bool:
    """Naive backtracking matcher, written independently of the implementation."""
    if not expr:
        return not key
    head, rest = expr[0], expr[1:]
    if head == "**":
        return any(_reference_match(rest, key[i:]) for i in range(len(key) + 1))
    if not key:
        return False
    return (head == "*" or head == key[0]) and _reference_match(rest, key[1:])


chunk = st.sampled_from(["a", "b", "c"])


@given(
    st.lists(st.one_of(chunk, st.just("*"), st.just("**")), min_size=1, max_size=7),
    st.lists(chunk, min_size=1, max_size=7),
)
def test_key_expr_matches_agrees_with_reference(expr: list[str], key: list[str]) -> None:
    assert key_expr_matches("/".join(expr), "/".join(key)) is _reference_match(expr, key)


@given(
    st.lists(st.one_of(chunk, st.just("*"), st.just("**")), min_size=1, max_size=7),
    st.lists(chunk, min_size=1, max_size=7),
)
def test_compiled_matcher_agrees(expr: list[str], key: list[str]) -> None:
    text_expr, text_key = "/".join(expr), "/".join(key)
    assert key_expr_matcher(text_expr)(text_key) is key_expr_matches(text_expr, text_key)


def test_compiled_matcher_rejects_invalid_expressions() -> None:
    with pytest.raises(ValueError, match="key expression"):
        key_expr_matcher("a//b")


@given(st.lists(chunk, min_size=1, max_size=8))
def test_a_key_matches_itself_and_double_star(key: list[str]) -> None:
    text = "/".join(key)
    assert key_expr_matches(text, text)
    assert key_expr_matches("**", text)
    assert key_expr_matches("/".join(["*"] * len(key)), text)
    assert not key_expr_matches("/".join(["*"] * (len(key) + 1)), text)


def test_liveliness_keys_round_trip() -> None:
    kb = KeyBuilder("ns1")
    assert kb.alive(7) == "fleet/ns1/alive/v/7"
    assert kb.parse_alive_key(kb.alive(7)) == 7
    assert kb.parse_alive_key("fleet/other/alive/v/7") is None
    assert kb.parse_alive_key(kb.alive_orchestrator()) is None
    assert key_expr_matches(kb.alive_vehicles(), kb.alive(3))
    assert not key_expr_matches(kb.alive_vehicles(), kb.alive_orchestrator())
