"""The commands of the vehicles started by hand (orchestrator/live_external.py): written to
the run folder one a line, printed, given to the waiting panel with who has joined, and
printed again for those that never joined."""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest

from orchestrator.live_external import EXTERNAL_FILE, ExternalVehicles
from tests.orchestrator.fleet_states import argv_of


def test_the_commands_are_written_one_a_line_printed_and_printed_again_if_missing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    external = ExternalVehicles(tmp_path / EXTERNAL_FILE)
    assert external.waiting() is None and external.missing == []
    external.announce({3: argv_of(3), 2: argv_of(2)})
    written = (tmp_path / EXTERNAL_FILE).read_text().splitlines()
    assert [shlex.split(line) for line in written] == [list(argv_of(2)), list(argv_of(3))]
    printed = capsys.readouterr().out.splitlines()
    assert printed == [f"external vehicle {v}: {shlex.join(argv_of(v))}" for v in (2, 3)]

    external.join(2)
    waiting = external.waiting()
    assert waiting is not None and waiting.file == str(tmp_path / EXTERNAL_FILE)
    assert [(c.vid, c.joined) for c in waiting.commands] == [(2, True), (3, False)]
    assert external.missing == [3]
    external.print_missing()
    again = capsys.readouterr().out.splitlines()
    assert again[0].startswith("vehicles started by hand that never joined")
    assert str(tmp_path / EXTERNAL_FILE) in again[0]
    assert again[1:] == [f"external vehicle 3: {shlex.join(argv_of(3))}"]

    external.join(3)
    external.print_missing()
    assert capsys.readouterr().out == ""
