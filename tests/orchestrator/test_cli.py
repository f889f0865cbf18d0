"""Tests for the ``fleet`` command line (orchestrator/cli.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from orchestrator.cli import COMMANDS, main

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "paper_triangle.toml"


def paper_text() -> str:
    return PAPER.read_text(encoding="utf-8")


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def edit(old: str, new: str) -> str:
    text = paper_text()
    assert old in text, old
    return text.replace(old, new, 1)


@pytest.fixture
def tiny(tmp_path: Path) -> Path:
    """The paper triangle cut to 3 s."""
    return write(tmp_path, edit("duration = 12.0", "duration = 3.0"), "tiny.toml")


def test_registry_has_the_subcommands() -> None:
    assert {"sim", "compare", "check"} <= set(COMMANDS)


def test_sim(tmp_path: Path, tiny: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert main(["sim", str(tiny), "--no-pictures", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "min distance" in printed
    assert "formation error" in printed
    assert "detected by" in printed
    assert str(out) in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 30 and summary["algorithm"] == "reconfigurable"
    assert summary["faults"] is True
    assert (out / "telemetry.jsonl").is_file() and (out / "timing.json").is_file()


def test_sim_options_and_default_folder(
    tmp_path: Path, tiny: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    argv = ["sim", str(tiny), "--algorithm", "naive", "--no-faults", "--seed", "5", "--no-pictures"]
    assert main(argv) == 0
    summary = json.loads((tmp_path / "runs/sim/paper_triangle/latest/summary.json").read_text())
    assert summary["algorithm"] == "naive"
    assert summary["faults"] is False
    assert summary["seed"] == 5
    assert summary["detections"] == []


@pytest.mark.parametrize("command", ["sim", "compare"])
def test_ctrl_c_in_a_simulated_run_exits_130_with_one_line(
    command: str,
    tmp_path: Path,
    tiny: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import orchestrator.compare
    import orchestrator.sim

    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(orchestrator.sim, "run_sim", interrupted)
    monkeypatch.setattr(orchestrator.compare, "run_sim", interrupted)
    assert main([command, str(tiny), "--out", str(tmp_path / "run")]) == 130
    captured = capsys.readouterr()
    assert captured.err == "interrupted (SIGINT)\n"
    assert not (tmp_path / "run" / "summary.json").exists()


def test_sim_exits_zero_whatever_the_verdict(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The paper's Algorithm 1 under the fault breaks d_min; the run still completes.
    argv = [
        "sim",
        str(PAPER),
        "--algorithm",
        "naive",
        "--no-pictures",
        "--out",
        str(tmp_path / "run"),
    ]
    assert main(argv) == 0
    assert "VIOLATED" in capsys.readouterr().out


def test_check(tmp_path: Path, tiny: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(PAPER), str(tiny)]) == 0
    assert capsys.readouterr().out.splitlines() == ["ok: paper_triangle", "ok: paper_triangle"]


def check_rejects(path: Path, key: str, capsys: pytest.CaptureFixture[str]) -> str:
    assert main(["check", str(path)]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(f"error: {path}: {key}: "), lines[0]
    assert "Traceback" not in captured.err
    # The runners report the same way.
    assert main(["sim", str(path), "--out", str(path.parent / "never")]) == 2
    assert capsys.readouterr().err.strip() == lines[0]
    assert not (path.parent / "never").exists()
    return lines[0]


def test_unknown_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path, edit("horizon = 20", "horizon = 20\ndtt = 0.1"))
    line = check_rejects(path, "timing.dtt", capsys)
    assert "unknown key" in line


def test_vehicles_with_one_neighbour(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Dropping a link of the triangle leaves two vehicles with one neighbour: both are named,
    one line each, under a count."""
    path = write(tmp_path, edit("[[links]]\nbetween = [1, 3]\n", ""))
    assert main(["check", str(path)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[0] == f"error: 2 errors in {path}:"
    assert [line.split(";")[0] for line in lines[1:]] == [
        f"  links: vehicle {vid} has 1 neighbour" for vid in (1, 3)
    ]


def test_negative_dt(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path, edit("dt = 0.1", "dt = -0.1"))
    line = check_rejects(path, "timing.dt", capsys)
    assert "must be in [0.001, 10]" in line


def test_link_to_missing_vehicle(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path, edit("between = [2, 3]", "between = [2, 7]"))
    line = check_rejects(path, r"links[1].between", capsys)
    assert "vehicle 7 is not defined" in line


def test_linked_slots_closer_than_d_min(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # the 5 m triangle with vehicle 2's slot moved to 3.5 m from vehicle 1's (they are linked)
    path = write(tmp_path, edit("2 = [7.5, 2.165064]", "2 = [6.0, 2.165064]"))
    line = check_rejects(path, "formations[1].slots", capsys)
    assert line.endswith(
        "vehicles 1 and 2 are linked but their slots are 3.50 m apart, below safety.d_min = 4.00 m"
    )


def test_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(tmp_path / "nope.toml")]) == 2
    assert capsys.readouterr().err.startswith(f"error: {tmp_path / 'nope.toml'}: <file>: ")


def test_check_reports_every_file(
    tmp_path: Path, tiny: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = write(tmp_path, edit("dt = 0.1", "dt = -0.1"), "bad.toml")
    assert main(["check", str(bad), str(tiny)]) == 2
    captured = capsys.readouterr()
    assert captured.out.strip() == "ok: paper_triangle"
    assert "timing.dt" in captured.err


@pytest.mark.parametrize(
    "argv",
    [
        [],
        ["fly"],
        ["sim"],
        ["sim", "x.toml", "--algorithm", "greedy"],
        ["sim", "x", "--seed", "-1"],
    ],
)
def test_usage_errors(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "usage:" in capsys.readouterr().err


def test_entry_point_subprocess() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "orchestrator", "check", str(PAPER)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok: paper_triangle"


def test_console_script() -> None:
    script = Path(sys.executable).parent / "fleet"
    if not script.exists():
        pytest.skip("the fleet console script is not installed in this environment")
    result = subprocess.run(
        [str(script), "check", "scenarios/paper_triangle.toml"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok: paper_triangle"


@pytest.mark.parametrize("bad", ["-0.5", "0.95"])
def test_live_refuses_a_stagger_outside_its_range_before_anything_starts(
    bad: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "never"
    scenario = Path(__file__).resolve().parents[2] / "scenarios" / "paper_triangle.toml"
    assert main(["live", str(scenario), "--headless", "--stagger", bad, "--out", str(out)]) == 2
    assert "--stagger" in capsys.readouterr().err
    assert not out.exists()


# ---- live and router: security options, checked before anything starts -------------------


def _made_folder(tmp_path: Path) -> Path:
    from bus.credentials import open_fleet_secrets

    folder = tmp_path / "creds"
    open_fleet_secrets(folder, vehicles=[1, 2])  # not the triangle's 1, 2, 3
    return folder


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--connect", "tcp/127.0.0.1:7447"], "--connect joins a router that requires credentials"),
        (["--credentials", "{tmp}/c", "--insecure"], "contradict"),
        (["--external-vehicles", "9"], "the scenario has no vehicles [9]"),
        (["--external-vehicles", "2"], "vehicles started by hand need their credentials"),
        (["--connect", "tcp/127.0.0.1:7447", "--credentials", "{tmp}/none"], "credentials folder"),
        (["--connect", "tcp/127.0.0.1:7447", "--credentials", "{made}"], "vehicles [3]"),
        (["--listen", "tls/127.0.0.1:7447"], "tls/ endpoints need TLS files"),
        (["--tls-ca", "{paper}"], "no endpoint is tls"),
        (
            ["--listen", "tls/127.0.0.1:7447", "--tls-cert", "{paper}", "--tls-key", "{paper}"],
            "need --tls-ca",
        ),
        (["--namespace", "other", "--credentials", "{made}"], "namespace"),
    ],
)
def test_live_security_options_that_do_not_fit_are_refused(
    args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    made = _made_folder(tmp_path)
    fill = {"tmp": str(tmp_path), "made": str(made), "paper": str(PAPER)}
    out = tmp_path / "never"
    argv = ["live", str(PAPER), "--headless", "--out", str(out)]
    assert main([*argv, *(a.format(**fill) for a in args)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err, err
    assert err.count("\n") == 1, err
    assert not out.exists()


def test_live_refuses_process_faults_on_external_vehicles(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    killing = write(
        tmp_path,
        paper_text() + '\n[[faults]]\nat = 2.0\nvehicle = 2\naction = "kill"\n',
        "kill.toml",
    )
    out = tmp_path / "never"
    argv = ["live", str(killing), "--headless", "--out", str(out), "--insecure"]
    assert main([*argv, "--external-vehicles", "2"]) == 2
    err = capsys.readouterr().err
    assert err == (
        "error: --external-vehicles: the script's process faults need the process (kill of"
        " vehicle 2 at 2 s): pass --no-faults, or let the orchestrator spawn them\n"
    )
    assert not out.exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ([], "needs --credentials DIR (a secure fleet), or --insecure"),
        (["--credentials", "{tmp}/new"], "pass --vehicles IDS"),
        (["--credentials", "{made}", "--vehicles", "1-3"], "holds credentials for vehicles"),
        (["--credentials", "{made}", "--insecure"], "contradict"),
        (["--insecure", "--vehicles", "1-3"], "go with --credentials"),
        (["--insecure", "--tls-cert", "{paper}", "--tls-key", "{paper}"], "no endpoint is tls"),
    ],
)
def test_router_security_options_that_do_not_fit_are_refused(
    args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    made = _made_folder(tmp_path)
    fill = {"tmp": str(tmp_path), "made": str(made), "paper": str(PAPER)}
    argv = ["router", "--listen", "tcp/127.0.0.1:7447", *(a.format(**fill) for a in args)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err, err
    assert not (tmp_path / "new").exists()
