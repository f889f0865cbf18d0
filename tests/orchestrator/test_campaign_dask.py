"""``fleet campaign --scheduler`` without processes (orchestrator/campaign_dask.py): the options,
a local campaign that never imports dask, and the code check, on an in-process Dask cluster
(``processes=False``: no socket, no process). Real schedulers and workers in other processes:
``tests/integration/test_campaign_cluster.py``."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from bench.short_campaign import short_families_toml
from orchestrator.campaign import ClusterError
from orchestrator.cli import main

HAVE_DASK = importlib.util.find_spec("distributed") is not None
needs_dask = pytest.mark.skipif(not HAVE_DASK, reason="needs the cluster extra")
SUBPROCESS_TIMEOUT_S = 120.0


@pytest.fixture(scope="module")
def short_toml(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return short_families_toml(tmp_path_factory.mktemp("families") / "short.toml")


@pytest.fixture(scope="module")
def in_process() -> Iterator[Any]:
    """A client of a one-worker, one-thread Dask cluster inside this process."""
    if not HAVE_DASK:
        pytest.skip("needs the cluster extra")
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
        ) as cluster,
        Client(cluster, set_as_default=False) as client,
    ):
        yield client


def _campaign(short_toml: Path, out: Path, *extra: str) -> list[str]:
    argv = ["campaign", str(short_toml), "--runs", "2", "--seed", "4", "--no-pictures"]
    return [*argv, "--out", str(out), *extra]


LOCAL_CAMPAIGN = """
import sys
from orchestrator.cli import main
code = main(sys.argv[1:])
print(sorted(m for m in sys.modules if m.split(".")[0] in ("dask", "distributed")
             or m == "orchestrator.campaign_dask"))
raise SystemExit(code)
"""


def test_a_local_campaign_never_imports_dask(short_toml: Path, tmp_path: Path) -> None:
    args = _campaign(short_toml, tmp_path, "--jobs", "1", "--all-algorithms-first", "0")
    done = subprocess.run(
        [sys.executable, "-c", LOCAL_CAMPAIGN, *args],
        capture_output=True,
        text=True,
        timeout=SUBPROCESS_TIMEOUT_S,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == "[]"
    assert (tmp_path / "campaign.json").is_file()


def test_scheduler_without_dask_says_what_to_install(
    short_toml: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.delitem(sys.modules, "orchestrator.campaign_dask", raising=False)
    for name in ("dask", "distributed"):
        monkeypatch.setitem(sys.modules, name, None)  # importing it raises ImportError
    args = _campaign(short_toml, tmp_path, "--scheduler", "tcp://127.0.0.1:8786")
    assert main(args) == 2
    assert "pip install 'drhc-fleet[cluster]'" in capsys.readouterr().err
    assert not (tmp_path / "draws.jsonl").exists()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--tls-cert", "{pem}"], "--tls-* go with --scheduler"),
        (["--scheduler", "tcp://127.0.0.1:1", "--index", "0"], "--index replays one draw"),
        (["--scheduler", "tls://127.0.0.1:1", "--tls-cert", "{pem}"], "go together"),
        (
            ["--scheduler", "tcp://127.0.0.1:1"]
            + [x for o in ("--tls-ca-file", "--tls-cert", "--tls-key") for x in (o, "{pem}")],
            "need a tls:// scheduler",
        ),
    ],
)
def test_cluster_options_that_do_not_go_together_are_refused(
    short_toml: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    extra: list[str],
    message: str,
) -> None:
    pem = tmp_path / "x.pem"
    pem.write_text("-----BEGIN CERTIFICATE-----\n")
    args = _campaign(short_toml, tmp_path / "out", *(x.format(pem=pem) for x in extra))
    assert main(args) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_jobs_and_scheduler_exclude_each_other(short_toml: Path, tmp_path: Path) -> None:
    with pytest.raises(SystemExit) as exc:
        main(_campaign(short_toml, tmp_path, "--jobs", "2", "--scheduler", "tcp://127.0.0.1:1"))
    assert exc.value.code == 2


@needs_dask
def test_an_unreachable_scheduler_is_an_error_naming_it() -> None:
    from orchestrator.campaign_dask import DaskRunner

    runner = DaskRunner("tcp://127.0.0.1:1", connect_timeout_s=2.0)
    with pytest.raises(ClusterError, match=r"cannot reach the Dask scheduler tcp://127\.0\.0\.1:1"):
        runner.connect()


@needs_dask
def test_a_tls_scheduler_without_its_files_is_refused_before_connecting(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from orchestrator.campaign_dask import DaskRunner

    monkeypatch.delenv("DASK_DISTRIBUTED__COMM__TLS__CA_FILE", raising=False)
    with pytest.raises(ClusterError, match="speaks TLS: give --tls-ca-file"):
        DaskRunner("tls://127.0.0.1:1").connect()


@needs_dask
def test_a_worker_with_other_code_is_refused_naming_it(in_process: Any) -> None:
    from orchestrator.campaign_dask import check_workers, fly_draw, worker_code_digest

    worker = next(iter(in_process.nthreads()))
    assert check_workers(in_process, worker_code_digest()) == 1
    with pytest.raises(ClusterError, match=f"worker {worker}.* runs other code"):
        check_workers(in_process, "0" * 64)
    # a worker that joins after the check: the draw itself refuses to fly
    future = in_process.submit(fly_draw, "{}", "x", 0, 0, 0, "0" * 64, pure=False)
    with pytest.raises(ClusterError, match=f"worker {worker}.* runs other code"):
        future.result()


@needs_dask
def test_the_in_process_cluster_gives_the_local_figures(short_toml: Path, in_process: Any) -> None:
    from agents.scenario import load_scenario
    from orchestrator.campaign import run_campaign
    from orchestrator.campaign_dask import DaskRunner

    sc = load_scenario(short_toml)
    arrived: list[int] = []
    address = in_process.scheduler.address
    runner = DaskRunner(address)
    on_cluster = run_campaign(
        sc, 2, 4, first=1, runner=runner, on_result=lambda r, _: arrived.append(r["index"])
    )
    local = run_campaign(sc, 2, 4, jobs=1, first=1)
    assert on_cluster.runs == local.runs and on_cluster.jobs == 1
    assert sorted(arrived) == [0, 1]
