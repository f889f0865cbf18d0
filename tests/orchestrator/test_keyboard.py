"""Tests for the keyboard control of the live run (orchestrator/keyboard.py)."""

from __future__ import annotations

import io
import os
import termios
import time

import pytest

from orchestrator.keyboard import ESC, Action, KeyMapper, KeyReader, refusal


def test_digit_toggles_fast_channel() -> None:
    m = KeyMapper((1, 2, 3))
    assert m.feed("2") == Action("toggle_fast", 2)
    assert m.feed("1") == Action("toggle_fast", 1)
    assert m.pending is None


def test_zero_is_vehicle_ten() -> None:
    assert KeyMapper(list(range(1, 11))).feed("0") == Action("toggle_fast", 10)
    assert KeyMapper([1, 2, 3]).feed("0") is None


def test_prefixes() -> None:
    m = KeyMapper([1, 2, 3])
    assert m.feed("s") is None
    assert m.pending == "s"
    assert m.feed("3") == Action("toggle_slow", 3)
    assert m.pending is None
    assert m.feed("k") is None
    assert m.feed("2") == Action("kill_restart", 2)
    assert m.feed("S") is None  # case-insensitive
    assert m.feed("1") == Action("toggle_slow", 1)
    assert m.feed_all("1s2k3q") == [
        Action("toggle_fast", 1),
        Action("toggle_slow", 2),
        Action("kill_restart", 3),
        Action("quit"),
    ]


def test_quit() -> None:
    m = KeyMapper([1, 2, 3])
    assert m.feed("q") == Action("quit")
    assert m.feed("Q") == Action("quit", None)
    m.feed("k")
    assert m.feed("q") == Action("quit")
    assert m.pending is None


def test_escape_cancels_prefix() -> None:
    m = KeyMapper([1, 2, 3])
    m.feed("k")
    assert m.feed(ESC) is None
    assert m.pending is None
    assert m.feed("2") == Action("toggle_fast", 2)  # not a kill


def test_unknown_keys_and_ids_ignored() -> None:
    m = KeyMapper([1, 2, 3])
    assert m.feed("x") is None
    assert m.feed("7") is None  # no vehicle 7
    assert m.feed(" ") is None
    assert m.feed("") is None
    assert m.feed("12") is None  # one character at a time
    m.feed("s")
    assert m.feed("7") is None  # unknown id consumes the prefix
    assert m.pending is None
    m.feed("s")
    assert m.feed("x") is None  # a non-prefix key cancels the prefix
    assert m.pending is None
    m.feed("s")
    m.feed("k")  # another prefix replaces it
    assert m.pending == "k"
    # an arrow key (ESC [ A) does nothing
    assert m.feed_all("\x1b[A") == []
    assert m.pending is None


def test_footer_text() -> None:
    m = KeyMapper([1, 2, 3])
    text = m.footer_text()
    for part in ("[123]", "toggle fast", "s[123]", "slow", "k[123]", "kill/restart", "q quit"):
        assert part in text
    assert "Esc" in text
    m.feed("s")
    assert "keys: s… slow channel of vehicle [123]?" in m.footer_text()
    assert "[0123456789]" not in KeyMapper(list(range(1, 11))).footer_text()
    assert "[1234567890]" in KeyMapper(list(range(1, 11))).footer_text()


def test_key_reader_is_a_noop_without_a_tty() -> None:
    with KeyReader(io.StringIO("123q")) as keys:
        assert not keys.active
        assert keys.get_nowait() == []
    with KeyReader() as keys:  # pytest captures stdin: not a tty
        assert not keys.active
        assert keys.get_nowait() == []


def test_key_reader_on_a_pty_reads_keys_and_restores_the_terminal() -> None:
    master, slave = os.openpty()
    stream = os.fdopen(slave, "r", closefd=True)
    try:
        before = termios.tcgetattr(slave)
        assert before[3] & termios.ICANON
        with KeyReader(stream) as keys:
            assert keys.active
            during = termios.tcgetattr(slave)
            assert not during[3] & termios.ICANON  # cbreak: no line buffering
            assert not during[3] & termios.ECHO
            os.write(master, "s2é".encode())
            got: list[str] = []
            deadline = time.monotonic() + 5.0
            while len(got) < 3 and time.monotonic() < deadline:
                got += keys.get_nowait()
                time.sleep(0.01)
            assert got == ["s", "2", "é"]
        assert not keys.active
        assert termios.tcgetattr(slave) == before
    finally:
        stream.close()
        os.close(master)


def test_key_reader_restores_the_terminal_on_exceptions() -> None:
    master, slave = os.openpty()
    stream = os.fdopen(slave, "r", closefd=True)
    try:
        before = termios.tcgetattr(slave)
        with pytest.raises(RuntimeError, match="boom"), KeyReader(stream):
            raise RuntimeError("boom")
        assert termios.tcgetattr(slave) == before
    finally:
        stream.close()
        os.close(master)


def test_legends_go_from_the_longest_to_the_shortest() -> None:
    for ids in ([1, 2, 3], [1, 2, 3, 4, 5, 6], list(range(1, 11))):
        m = KeyMapper(ids)
        for prefix in ("", "s", "k"):
            if prefix:
                m.feed(prefix)
            forms = m.legends()
            assert all(f.startswith("keys: ") for f in forms)
            assert [len(f) for f in forms] == sorted((len(f) for f in forms), reverse=True)
            assert len(forms[-1]) <= 60, forms[-1]
            if prefix:
                assert all(f.startswith(f"keys: {prefix}… ") for f in forms)
                m.feed(ESC)
    assert KeyMapper([1, 2, 3]).legends(finished=True)[-1] == "keys: q quit"


def test_action_keys_and_refusal() -> None:
    m = KeyMapper(list(range(1, 11)))
    assert [a.keys for a in m.feed_all("2s3k0q")] == ["2", "s3", "k0", "q"]
    assert refusal(-0.5, 12.0) == "the fleet is not flying yet"
    assert refusal(0.0, 12.0) is None and refusal(11.99, 12.0) is None
    assert refusal(12.0, 12.0) == "the run has ended"
