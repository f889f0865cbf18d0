"""``fleet campaign --scheduler`` on a Dask cluster of real processes (tests/integration/
dask_cluster.py): a ``dask scheduler`` and two ``dask worker``s on 127.0.0.1, started and ended
by this module and proven gone (``module_tracker``).

On 50 draws of the short family campaign (bench/short_campaign.py), each run of
``fleet campaign`` in its own process, ``campaign.json`` and ``campaign.csv`` are byte for byte
those of the local pool:

* on the cluster as it is (every socket of the cluster listening on 127.0.0.1 only);
* with a worker SIGKILLed while it holds a draw, after some draws arrived: each draw logged
  once, none lost;
* interrupted (SIGINT) after some draws (exit 130, one line) and run again with ``--resume``:
  only the others flown;
* with its scheduler SIGKILLed after some draws (exit 1, one line naming it) and run again with
  ``--resume`` on another scheduler;

a worker that runs other code is refused, by name, before any draw flies; and over mutual TLS
(``tls://``, certificates made by ``openssl``) the campaign flies with ``--tls-*`` only.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import signal
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from bench.short_campaign import short_families_toml
from orchestrator.cli import main
from tests.helpers import make_tls_files
from tests.integration.dask_cluster import DaskCluster
from tests.integration.procs import REPO, Proc, ProcessTracker, wait_for
from tests.integration.sockets import LOOPBACK, sockets_of

pytestmark = [
    pytest.mark.integration,
    pytest.mark.long,  # 3-5 min on this machine: make test-long (the unit tests stay in make test)
    pytest.mark.timeout(600),  # a local and a cluster campaign of 50 draws in the first test
    pytest.mark.skipif(
        importlib.util.find_spec("distributed") is None, reason="needs the cluster extra"
    ),
]

RUNS = 50
SEED = 7
FIRST = 1  # draws flown with all four algorithms (--all-algorithms-first)
CAMPAIGN_TIMEOUT = 280.0  # s for 50 short draws on two workers of a loaded 2-core machine
ARRIVED = 8  # draws logged before the kill or the interrupt
REPORT_FILES = ("campaign.json", "campaign.csv")
TLS_RUNS = 3  # draws flown over TLS


@pytest.fixture(scope="module")
def short_toml(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return short_families_toml(tmp_path_factory.mktemp("families") / "short.toml")


def _args(short_toml: Path, out: Path) -> list[str]:
    return [
        "campaign",
        str(short_toml),
        "--runs",
        str(RUNS),
        "--seed",
        str(SEED),
        "--all-algorithms-first",
        str(FIRST),
        "--out",
        str(out),
    ]


@pytest.fixture(scope="module")
def local_report(short_toml: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The folder of the campaign on the local pool (two spawn-started processes)."""
    out = tmp_path_factory.mktemp("local")
    assert main([*_args(short_toml, out), "--jobs", "2"]) == 0
    return out


@pytest.fixture(scope="module")
def cluster(
    module_tracker: ProcessTracker, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[DaskCluster]:
    dask = DaskCluster(module_tracker, tmp_path_factory.mktemp("dask"))
    try:
        for name in ("worker-a", "worker-b"):
            dask.start_worker(name)
        yield dask
    finally:
        dask.close()


def _campaign(
    tracker: ProcessTracker, short_toml: Path, out: Path, address: str, *extra: str
) -> Proc:
    argv = [sys.executable, "-m", "orchestrator", *_args(short_toml, out), "--scheduler", address]
    return tracker.spawn([*argv, *extra])


def _logged(out: Path) -> list[int]:
    """The indices of the draws in ``out/draws.jsonl`` (complete lines after the header)."""
    try:
        lines = (out / "draws.jsonl").read_bytes().split(b"\n")[1:-1]
    except OSError:
        return []
    return [json.loads(line)["index"] for line in lines]


def _wait_logged(proc: Proc, out: Path, count: int) -> list[int]:
    def arrived() -> list[int] | None:
        if proc.popen.poll() is not None:
            raise AssertionError(f"the campaign ended early:\n{proc.output()}")
        found = _logged(out)
        return found if len(found) >= count else None

    found: list[int] = wait_for(arrived, CAMPAIGN_TIMEOUT, f"{count} draws logged in {out}")
    return found


def _assert_same_report(out: Path, local: Path) -> None:
    for name in REPORT_FILES:
        assert (out / name).read_bytes() == (local / name).read_bytes(), name
    assert sorted(_logged(out)) == list(range(RUNS))  # each draw logged once


def test_the_cluster_gives_the_local_report_listening_on_loopback_only(
    cluster: DaskCluster,
    module_tracker: ProcessTracker,
    short_toml: Path,
    local_report: Path,
    tmp_path: Path,
) -> None:
    for pid in cluster.pids():
        listening = [s for s in sockets_of(pid) if s.listening]
        assert listening, f"pid {pid} listens nowhere"
        assert all(s.local == LOOPBACK for s in listening), (pid, listening)
    proc = _campaign(module_tracker, short_toml, tmp_path, cluster.address)
    assert proc.wait_exit(CAMPAIGN_TIMEOUT) == 0, proc.output()
    assert f"on the Dask cluster of {cluster.address}" in proc.output()
    assert "on 2 worker(s)" in proc.output()
    _assert_same_report(tmp_path, local_report)


def test_a_worker_killed_mid_campaign_loses_no_draw(
    cluster: DaskCluster,
    module_tracker: ProcessTracker,
    short_toml: Path,
    local_report: Path,
    tmp_path: Path,
) -> None:
    proc = _campaign(module_tracker, short_toml, tmp_path, cluster.address)
    _wait_logged(proc, tmp_path, ARRIVED)
    assert not [s for s in sockets_of(proc.pid) if s.listening]  # the client only connects
    busy = wait_for(
        lambda: [name for name, n in cluster.processing().items() if n > 0],
        CAMPAIGN_TIMEOUT,
        "a worker holding a draw",
    )
    cluster.kill_worker(busy[0])
    assert proc.popen.poll() is None and len(_logged(tmp_path)) < RUNS  # killed mid-campaign
    cluster.start_worker("worker-c")  # as a nanny would: two workers again
    assert proc.wait_exit(CAMPAIGN_TIMEOUT) == 0, proc.output()
    _assert_same_report(tmp_path, local_report)


def test_an_interrupted_campaign_resumes_on_the_cluster(
    cluster: DaskCluster,
    module_tracker: ProcessTracker,
    short_toml: Path,
    local_report: Path,
    tmp_path: Path,
) -> None:
    first = _campaign(module_tracker, short_toml, tmp_path, cluster.address)
    _wait_logged(first, tmp_path, ARRIVED)
    first.popen.send_signal(signal.SIGINT)
    assert first.wait_exit(CAMPAIGN_TIMEOUT) == 130, first.output()
    done = _logged(tmp_path)
    assert ARRIVED <= len(done) < RUNS and len(set(done)) == len(done)
    assert first.stderr == [
        f"interrupted (SIGINT) after {len(done)} of {RUNS} draws, logged in"
        f" {tmp_path / 'draws.jsonl'}; resume with --resume"
    ]
    assert not (tmp_path / "campaign.json").exists()
    wait_for(  # the client gone, its draws are dropped: the workers are free
        lambda: not any(cluster.processing().values()), CAMPAIGN_TIMEOUT, "idle workers"
    )
    again = _campaign(module_tracker, short_toml, tmp_path, cluster.address, "--resume")
    assert again.wait_exit(CAMPAIGN_TIMEOUT) == 0, again.output()
    assert f"resumed: {len(done)} of {RUNS} draws" in again.output()
    _assert_same_report(tmp_path, local_report)  # each draw once: none flown again
    timing = json.loads((tmp_path / "campaign_timing.json").read_text())
    assert timing["resumed"] == len(done)


def test_a_lost_scheduler_ends_the_campaign_which_resumes_on_another(
    cluster: DaskCluster,
    tracker: ProcessTracker,
    short_toml: Path,
    local_report: Path,
    tmp_path: Path,
) -> None:
    """The scheduler SIGKILLed mid-campaign: one error line naming it, exit 1, the draws
    received logged; ``--resume`` on another scheduler (the module's) finishes the report."""
    (tmp_path / "doomed").mkdir()
    doomed = DaskCluster(tracker, tmp_path / "doomed")
    try:
        doomed.start_worker("worker-d")
        out = tmp_path / "out"
        proc = _campaign(tracker, short_toml, out, doomed.address)
        _wait_logged(proc, out, ARRIVED)
        doomed.kill_scheduler()
        assert proc.wait_exit(CAMPAIGN_TIMEOUT) == 1, proc.output()
    finally:
        doomed.close()
    done = _logged(out)
    assert ARRIVED <= len(done) < RUNS and len(set(done)) == len(done)
    assert proc.stderr == [
        f"error: lost the Dask scheduler {doomed.address}; the draws so far are logged: go on"
        f" with --resume against a running scheduler (draws so far: {out / 'draws.jsonl'})"
    ]
    assert not (out / "campaign.json").exists()
    again = _campaign(tracker, short_toml, out, cluster.address, "--resume")
    assert again.wait_exit(CAMPAIGN_TIMEOUT) == 0, again.output()
    assert f"resumed: {len(done)} of {RUNS} draws" in again.output()
    _assert_same_report(out, local_report)


def test_a_worker_running_other_code_is_refused_by_name(
    cluster: DaskCluster, module_tracker: ProcessTracker, short_toml: Path, tmp_path: Path
) -> None:
    other = tmp_path / "other"
    for package in ("agents", "bus", "orchestrator"):
        shutil.copytree(
            REPO / package, other / package, ignore=shutil.ignore_patterns("__pycache__")
        )
    with (other / "orchestrator" / "campaign_runs.py").open("a") as f:
        f.write("\n# another version of the code\n")
    cluster.start_worker("other-code", env={"PYTHONPATH": str(other)})
    try:
        address = cluster.addresses()["other-code"]
        out = tmp_path / "out"
        proc = _campaign(module_tracker, short_toml, out, cluster.address)
        assert proc.wait_exit(CAMPAIGN_TIMEOUT) == 1, proc.output()
        message = "\n".join(proc.stderr)
        assert f"worker {address} (other-code) runs other code" in message
        assert "worker-" not in message  # the others run this checkout's code
        assert _logged(out) == []
    finally:
        cluster.stop_worker("other-code")


def test_a_tls_cluster_needs_the_files_and_gives_the_same_draws(
    tracker: ProcessTracker, short_toml: Path, local_report: Path, tmp_path: Path
) -> None:
    tls = make_tls_files(tmp_path / "tls", usage="serverAuth,clientAuth")
    if tls is None:
        pytest.skip("needs the openssl command to make test certificates")
    secure = DaskCluster(tracker, tmp_path, tls)
    try:
        secure.start_worker("worker-tls")
        assert secure.address.startswith("tls://127.0.0.1:")
        files = [
            "--tls-ca-file",
            str(tls.ca),
            "--tls-cert",
            str(tls.cert),
            "--tls-key",
            str(tls.key),
        ]
        out = tmp_path / "out"
        proc = _campaign(tracker, short_toml, out, secure.address, "--runs", str(TLS_RUNS), *files)
        assert proc.wait_exit(CAMPAIGN_TIMEOUT) == 0, proc.output()
        local = json.loads((local_report / "campaign.json").read_text())["runs"]
        assert json.loads((out / "campaign.json").read_text())["runs"] == local[:TLS_RUNS]
        plain = _campaign(tracker, short_toml, tmp_path / "plain", secure.address)
        assert plain.wait_exit(CAMPAIGN_TIMEOUT) == 1
        assert "speaks TLS: give --tls-ca-file" in "\n".join(plain.stderr)
    finally:
        secure.close()
