"""The ``fleet`` command line follows the conventions (orchestrator/cli.py, cli_output.py):
``--version``, every subcommand listed and with a runnable example in its ``--help``, the exit
codes shown, defaults that are true, range checks with exit 2 and ``--fail-on-violation``."""

from __future__ import annotations

import json
import shlex
from importlib import metadata
from pathlib import Path

import pytest

from bench.short_campaign import short_families_toml
from orchestrator.cli import COMMANDS, build_parser, main
from orchestrator.cli_output import EXIT_CODES_HELP, EXIT_VIOLATION

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "paper_triangle.toml"


def _help(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--help"])
    assert exc.value.code == 0
    return capsys.readouterr().out


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"fleet {metadata.version('drhc-fleet')}"


def test_the_top_level_help_lists_every_subcommand(capsys: pytest.CaptureFixture[str]) -> None:
    text = _help([], capsys)
    for name, command in COMMANDS.items():
        assert f"  {name:<9} {command.help}" in text, name
    assert EXIT_CODES_HELP in text


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_subcommand_help_has_a_runnable_example_and_the_exit_codes(
    name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    command = COMMANDS[name]
    text = _help([name], capsys)
    assert command.examples, f"{name} has no example"
    assert "examples:" in text and EXIT_CODES_HELP in text
    for example in command.examples:
        assert f"  {example}\n" in text
        words = shlex.split(example)
        words = words[: next((n for n, w in enumerate(words) if w in (">", "|")), len(words))]
        assert words[:2] == ["fleet", name], example
        args = build_parser().parse_args(words[1:])  # parses (a usage error exits)
        assert args.command == name
        for word in words[2:]:
            if word.startswith("scenarios/") and "*" not in word:
                assert (ROOT / word).is_file(), f"{example}: {word} does not exist"


def test_live_help_gives_its_own_default_folder_and_no_seed(
    capsys: pytest.CaptureFixture[str],
) -> None:
    text = _help(["live"], capsys)
    assert "runs/live/<scenario name>" in text and "runs/sim/" not in text
    assert "--seed" not in text
    with pytest.raises(SystemExit) as exc:
        main(["live", str(PAPER), "--seed", "3"])
    assert exc.value.code == 2
    assert "--seed" in capsys.readouterr().err


@pytest.mark.parametrize(("index", "runs"), [("50", "20"), ("20", "20")])
def test_a_campaign_index_outside_its_runs_is_refused(
    index: str, runs: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    campaign = ROOT / "scenarios" / "campaign_triangle.toml"
    argv = ["campaign", str(campaign), "--runs", runs, "--index", index]
    assert main([*argv, "--out", str(tmp_path)]) == 2
    assert f"--index {index}" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_fail_on_violation_fails_a_violating_run_only(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The paper's Algorithm 1 under its fault breaks d_min between linked vehicles, Algorithm
    2 does not: with the flag only the first exits 1, after writing its results."""
    naive = ["sim", str(PAPER), "--algorithm", "naive", "--no-pictures", "--fail-on-violation"]
    assert main([*naive, "--out", str(tmp_path / "naive")]) == EXIT_VIOLATION
    assert "--fail-on-violation" in capsys.readouterr().err
    summary = json.loads((tmp_path / "naive" / "summary.json").read_text())
    assert summary["min_distance_linked"] < summary["d_min"]
    assert main([*naive[:-1], "--out", str(tmp_path / "naive-0")]) == 0
    safe = [
        "sim",
        str(PAPER),
        "--no-pictures",
        "--fail-on-violation",
        "--out",
        str(tmp_path / "safe"),
    ]
    assert main(safe) == 0
    capsys.readouterr()
    # compare: only the cases that claim safety count (algorithm 1 violates here)
    compare = ["compare", str(PAPER), "--no-pictures", "--fail-on-violation"]
    compare += ["--out", str(tmp_path / "cmp")]
    assert main(compare) == 0
    result = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert result["verdicts"] == {"fault-free": True, "algorithm 1": False, "algorithm 2": True}


def test_fail_on_violation_fails_a_campaign_with_an_unsafe_claimed_draw(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A campaign fails with the flag when a fault-free or Algorithm 2 draw was not
    collision-free (one draw's Algorithm 2 verdict is flipped here: the shipped controller
    gives no such draw in a few), and not for Algorithm 1's expected failures."""
    import orchestrator.campaign_cli as campaign_cli

    real = campaign_cli.run_campaign

    def one_unsafe(*args: object, **kwargs: object) -> object:
        result = real(*args, **kwargs)  # type: ignore[arg-type]
        result.runs[1]["algorithm 2"] = {**result.runs[1]["algorithm 2"], "collision_free": False}
        return result

    toml = short_families_toml(tmp_path / "short.toml")
    argv = ["campaign", str(toml), "--runs", "2", "--seed", "1", "--jobs", "1"]
    argv += ["--all-algorithms-first", "0", "--fail-on-violation"]
    assert main([*argv, "--out", str(tmp_path / "safe")]) == 0
    monkeypatch.setattr(campaign_cli, "run_campaign", one_unsafe)
    assert main([*argv, "--out", str(tmp_path / "unsafe")]) == EXIT_VIOLATION
    assert "algorithm 2 draws" in capsys.readouterr().err
    report = json.loads((tmp_path / "unsafe" / "campaign.json").read_text())
    assert report["not_collision_free"]["algorithm 2"] == [1]


def test_a_run_without_telemetry_has_no_verdict_rather_than_a_violation() -> None:
    """A live run stopped before any row arrived has no minimum distance: the printout says
    so, and it never says VIOLATED without a distance."""
    from rich.console import Console

    from orchestrator.cli_output import print_summary

    summary = {
        "scenario": "s", "algorithm": "reconfigurable", "faults": False, "seed": 0, "steps": 120,
        "dt": 0.1, "d_min": 4.0, "min_distance": None, "steps_below_d_min": 0,
        "formation_error_rms": None, "formation_error_final": None, "detections": [],
        "qp_failures": 0, "fallback_steps": 0,
    }  # fmt: skip
    console = Console(record=True, width=120)
    print_summary(console, summary, Path("out"))
    text = console.export_text()
    assert "no verdict: nothing flown" in text and "VIOLATED" not in text
    console = Console(record=True, width=120)
    print_summary(console, {**summary, "min_distance": 3.9}, Path("out"))
    assert "VIOLATED" in console.export_text()
