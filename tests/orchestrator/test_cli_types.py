"""Option types of the ``fleet`` command line (orchestrator/cli_types.py): a bad value of any
option of ``fleet live``, ``router``, ``sim`` and ``campaign`` ends in one error line naming the
option and exit code 2, never a traceback; valid values parse as they always did."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from orchestrator import cli_types
from orchestrator.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[2]
PAPER = str(ROOT / "scenarios" / "paper_triangle.toml")

BAD_ENDPOINTS = [
    "tcp/0.0.0.0:7447",  # every interface
    "tcp/[::]:7447",
    "0.0.0.0",
    "udp/127.0.0.1:7447",
    "quic/127.0.0.1:7447",
    "tcp/127.0.0.1:99999",
    "tcp/127.0.0.1:0",
    "tcp/127.0.0.1",
    "tcp/224.0.0.224:7446",  # multicast
    "tcp/0:7447",  # a resolver reads "0" as 0.0.0.0
    "tcp/127.1:7447",
    "tcp/host:7447#iface=lo",
    "",
    ",",
]

BAD = [
    *(
        ["live", PAPER, "--speed", s]
        for s in ("inf", "-inf", "nan", "1e-300", "0", "-1", "x", "1e9")
    ),
    *(["live", PAPER, "--listen", e] for e in BAD_ENDPOINTS),
    *(["live", PAPER, "--connect", e] for e in BAD_ENDPOINTS[:6]),
    *(["live", PAPER, "--namespace", n] for n in ("a/b", "", "a b", "x" * 65, "fleet/**")),
    *(["router", "--listen", e] for e in BAD_ENDPOINTS),
    ["router", "--allow-remote", "--listen", "tcp/0.0.0.0:7447"],
    ["router", "--allow-remote", "--listen", "udp/10.0.0.1:7447"],
    *(["sim", PAPER, "--seed", s] for s in ("-1", str(2**63), "9" * 5000, "1.5")),
    *(["campaign", PAPER, "--runs", r] for r in ("0", str(10**7), "many")),
    *(["campaign", PAPER, "--jobs", j] for j in ("0", "100000")),
    *(["campaign", PAPER, "--index", i] for i in ("-1", str(10**6))),
    *(
        ["live", PAPER, "--external-vehicles", v]
        for v in ("", "a", "3-1", "-1", "1-65", "1,,2", "01", str(2**53 + 1))
    ),
    ["router", "--listen", "tcp/127.0.0.1:7447", "--vehicles", "1-x"],
    ["live", PAPER, "--tls-ca", "/no/such/ca.pem"],
    ["router", "--listen", "tls/127.0.0.1:7447", "--tls-cert", "/no/such/cert.pem"],
    ["live", PAPER, "--secure", "--insecure"],
]


def _option(argv: list[str]) -> str:
    return next(a for a in reversed(argv) if a.startswith("--") and a != "--allow-remote")


@pytest.mark.parametrize("argv", BAD, ids=[" ".join(a[:1] + a[2:])[:60] for a in BAD])
def test_a_bad_option_is_one_error_line_and_exit_2(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"fleet {argv[0]}: error: argument {_option(argv)}"), err
    assert "Traceback" not in err


@pytest.mark.parametrize(
    "argv",
    [
        ["router", "--listen", "tcp/10.1.2.3:7447"],
        ["router", "--listen", "tcp/127.0.0.1:7447,tcp/fleet-host:7447"],
        ["live", PAPER, "--connect", "tcp/fleet-host:7447"],
        ["live", PAPER, "--listen", "tcp/[::1]:7447"],
    ],
)
def test_a_remote_endpoint_needs_allow_remote(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith(f"error: argument {_option(argv)}: endpoint ")
    assert "pass --allow-remote" in err


def test_the_entry_point_exits_2_without_a_traceback() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "orchestrator", "router", "--listen", "tcp/0.0.0.0:7447"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        check=False,
    )
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines()[-1] == (
        "fleet router: error: argument --listen: endpoint 'tcp/0.0.0.0:7447': 0.0.0.0 is a"
        " wildcard address (every interface); give an explicit one, e.g. 127.0.0.1"
    )


@pytest.mark.parametrize(
    ("argv", "attribute", "value"),
    [
        (["live", PAPER], "speed", 1.0),
        (["live", PAPER, "--speed", "0.5"], "speed", 0.5),
        (["live", PAPER, "--speed", str(cli_types.MAX_SPEED)], "speed", cli_types.MAX_SPEED),
        (["live", PAPER], "listen", []),
        (["live", PAPER, "--listen", "tcp/127.0.0.1:7447"], "listen", ["tcp/127.0.0.1:7447"]),
        (
            ["live", PAPER, "--listen", "tcp/127.0.0.1:7447, tcp/localhost:7448"],
            "listen",
            ["tcp/127.0.0.1:7447", "tcp/localhost:7448"],
        ),
        (
            ["live", PAPER, "--allow-remote", "--connect", "tcp/192.168.1.10:7447"],
            "connect",
            ["tcp/192.168.1.10:7447"],
        ),
        (
            ["router", "--allow-remote", "--listen", "tcp/fleet-host.example:7447"],
            "listen",
            ["tcp/fleet-host.example:7447"],
        ),
        (["live", PAPER, "--namespace", "run_1-a"], "namespace", "run_1-a"),
        (["live", PAPER, "--listen", "tls/127.0.0.1:7447"], "listen", ["tls/127.0.0.1:7447"]),
        (["live", PAPER], "insecure", False),
        (["live", PAPER, "--secure"], "insecure", False),
        (["live", PAPER, "--insecure"], "insecure", True),
        (["live", PAPER], "external_vehicles", ()),
        (["live", PAPER, "--external-vehicles", "3,2"], "external_vehicles", (2, 3)),
        (
            ["router", "--listen", "tcp/127.0.0.1:7447", "--vehicles", "1-3,7"],
            "vehicles",
            (1, 2, 3, 7),
        ),
        (["live", PAPER], "namespace", None),
        (["sim", PAPER, "--seed", "0"], "seed", 0),
        (["sim", PAPER, "--seed", str(2**63 - 1)], "seed", 2**63 - 1),
        (["campaign", PAPER, "--runs", "6", "--jobs", "2"], "jobs", 2),
        (["campaign", PAPER, "--index", "0"], "index", 0),
        (["campaign", PAPER], "runs", None),  # DEFAULT_RUNS when run: --index checks a given one
    ],
)
def test_valid_options_parse_as_given(argv: list[str], attribute: str, value: object) -> None:
    args = build_parser().parse_args(argv)
    assert getattr(args, attribute) == value
    assert cli_types.endpoint_problem(args) is None
