"""The campaign's draw log (orchestrator/campaign_log.py) and ``fleet campaign --resume``: an
interrupted or shorter campaign, resumed, writes the same ``campaign.json`` byte for byte."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench.short_campaign import short_families_toml
from orchestrator.campaign_log import (
    LOG_FILE,
    CampaignLogError,
    DrawLog,
    code_digest,
    log_header,
)
from orchestrator.cli import main

HEADER = log_header({"name": "x", "dt": 0.1}, seed=3, first=1, code="a")


def _result(index: int) -> dict[str, object]:
    return {"index": index, "family": "fast", "fault-free": {"min": 4.0 + index / 3}}


def test_logged_draws_read_back_exactly(tmp_path: Path) -> None:
    with DrawLog(tmp_path, HEADER, resume=False) as log:
        for index in (2, 0, 1):
            log.append(_result(index), wall_s=0.5 + index)
    with DrawLog(tmp_path, HEADER, resume=True) as log:
        assert sorted(log.done) == [0, 1, 2]
        assert log.done[1].result == _result(1) and log.done[2].wall_s == 2.5
        log.append(_result(3), wall_s=0.1)
    with DrawLog(tmp_path, HEADER, resume=True) as log:
        assert sorted(log.done) == [0, 1, 2, 3]
    with DrawLog(tmp_path, HEADER, resume=False) as log:  # no --resume: a new log
        assert log.done == {}
    assert (tmp_path / LOG_FILE).read_text().count("\n") == 1


def test_a_line_cut_off_by_a_kill_is_dropped_and_flown_again(tmp_path: Path) -> None:
    with DrawLog(tmp_path, HEADER, resume=False) as log:
        log.append(_result(0), wall_s=1.0)
    path = tmp_path / LOG_FILE
    whole = path.read_bytes()
    path.write_bytes(whole + b'{"index": 1, "wall_s": 1.0, "res')
    with DrawLog(tmp_path, HEADER, resume=True) as log:
        assert sorted(log.done) == [0]
        log.append(_result(1), wall_s=1.0)
    with DrawLog(tmp_path, HEADER, resume=True) as log:
        assert sorted(log.done) == [0, 1]
    path.write_bytes(b'{"kind": "fleet-ca')  # cut inside the header: start again
    with DrawLog(tmp_path, HEADER, resume=True) as log:
        assert log.done == {}
    assert json.loads(path.read_text().splitlines()[0]) == HEADER


@pytest.mark.parametrize(
    ("header", "named"),
    [
        (log_header({"name": "x", "dt": 0.1}, seed=4, first=1, code="a"), "seed"),
        (log_header({"name": "x", "dt": 0.1}, 3, first=2, code="a"), "all_algorithms_first"),
        (log_header({"name": "x", "dt": 0.2}, seed=3, first=1, code="a"), "scenario"),
        (log_header({"name": "x", "dt": 0.1}, seed=3, first=1, code="b"), "code"),
    ],
)
def test_a_log_of_another_campaign_is_refused_naming_the_difference(
    tmp_path: Path, header: dict[str, object], named: str
) -> None:
    with DrawLog(tmp_path, HEADER, resume=False) as log:
        log.append(_result(0), wall_s=1.0)
    with pytest.raises(CampaignLogError, match=f"differs in: {named}"):
        DrawLog(tmp_path, header, resume=True)


@pytest.mark.parametrize(
    ("line", "message"),
    [
        (b"not json", "line 3 is not a logged draw"),
        (b'{"index": 1, "wall_s": 1.0}', "line 3 is not a logged draw"),
        (b'{"index": 1, "wall_s": 1.0, "result": {"index": 2}}', "line 3: the result is not"),
    ],
)
def test_a_bad_line_inside_the_log_is_an_error_naming_it(
    tmp_path: Path, line: bytes, message: str
) -> None:
    with DrawLog(tmp_path, HEADER, resume=False) as log:
        log.append(_result(0), wall_s=1.0)
    path = tmp_path / LOG_FILE
    path.write_bytes(path.read_bytes() + line + b"\n")
    with pytest.raises(CampaignLogError, match=message):
        DrawLog(tmp_path, HEADER, resume=True)


def test_the_code_digest_follows_every_source_byte(tmp_path: Path) -> None:
    for package in ("agents", "bus", "orchestrator"):
        (tmp_path / package / "sub").mkdir(parents=True)
        (tmp_path / package / "sub" / "m.py").write_text("x = 1\n")
    first = code_digest(tmp_path)
    assert code_digest(tmp_path) == first and len(first) == 64
    (tmp_path / "bus" / "sub" / "m.py").write_text("x = 2\n")
    assert code_digest(tmp_path) != first
    assert code_digest() == log_header({}, 0, 0)["code"]  # the installed tree's, by default


def test_a_resumed_campaign_writes_the_same_report(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    toml = short_families_toml(tmp_path / "short.toml")
    base = ["campaign", str(toml), "--seed", "5", "--jobs", "1", "--all-algorithms-first", "1"]
    base.append("--no-pictures")
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    assert main([*base, "--runs", "4", "--out", str(whole)]) == 0
    assert main([*base, "--runs", "2", "--out", str(parts)]) == 0
    log = parts / LOG_FILE
    # a kill in the middle of writing draw 2's line, after draws 0 and 1
    log.write_bytes(log.read_bytes() + b'{"index": 2, "wal')
    capsys.readouterr()
    assert main([*base, "--runs", "4", "--out", str(parts), "--resume"]) == 0
    out = capsys.readouterr().out
    assert "resumed: 2 of 4 draws" in out
    for name in ("campaign.json", "campaign.csv"):
        assert (parts / name).read_bytes() == (whole / name).read_bytes(), name
    timing = json.loads((parts / "campaign_timing.json").read_text())
    assert timing["runs"] == 4 and timing["resumed"] == 2
    logged = [json.loads(line)["index"] for line in log.read_text().splitlines()[1:]]
    assert sorted(logged) == [0, 1, 2, 3]
    # off a terminal, progress comes as lines
    assert "4/4 draws" in out
