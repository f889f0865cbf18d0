"""A Dask cluster of real processes for the tests: ``dask scheduler`` and ``dask worker``s on
127.0.0.1 only (``--host``, dashboard off and its HTTP server on 127.0.0.1, port 0: no fixed
port), started through a :class:`ProcessTracker` (so cleanup proves them gone), each worker's
scratch folder in the test's, and ended by SIGTERM. The test's own client watches the scheduler (workers registered, draws processing)."""

from __future__ import annotations

import json
import signal
import sys
from pathlib import Path
from typing import Any

from bus.zenoh_config import TlsFiles
from tests.integration.procs import Proc, ProcessTracker, wait_for

HOST = "127.0.0.1"
DASK = Path(sys.executable).with_name("dask")  # the console script: sys.path[0] is not the repo
START_TIMEOUT = 60.0  # s for the scheduler to write its file, a worker to register
STOP_TIMEOUT = 30.0  # s for a process to end after SIGTERM
LOOPBACK_ONLY = (
    "--host",
    HOST,
    "--no-dashboard",
    "--dashboard-address",
    f"{HOST}:0",  # the HTTP server (health, metrics) starts even without the dashboard
)


def _scheduler_file(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("address") else None


class DaskCluster:
    """A scheduler (``address``) and named workers, one thread each, without a nanny (the
    worker is the process started, so a SIGKILL kills it mid-draw). ``tls``: the cluster speaks
    mutual TLS with these files (:class:`TlsFiles`, one certificate for every peer)."""

    def __init__(self, tracker: ProcessTracker, folder: Path, tls: TlsFiles | None = None) -> None:
        from distributed import Client
        from distributed.security import Security

        self.tracker = tracker
        self.folder = folder
        self.tls_options: list[str] = []
        security = None
        if tls is not None:
            files = {"--tls-ca-file": tls.ca, "--tls-cert": tls.cert, "--tls-key": tls.key}
            self.tls_options = [x for option, path in files.items() for x in (option, str(path))]
            security = Security(
                tls_ca_file=str(tls.ca),
                tls_client_cert=str(tls.cert),
                tls_client_key=str(tls.key),
                require_encryption=True,
            )
        file = folder / "scheduler.json"
        file.unlink(missing_ok=True)  # the address is read from the one this scheduler writes
        argv = [str(DASK), "scheduler", *LOOPBACK_ONLY, *self.tls_options]
        argv += ["--protocol", "tls"] if tls is not None else []
        self.scheduler = tracker.spawn([*argv, "--port", "0", "--scheduler-file", str(file)])
        found = wait_for(lambda: _scheduler_file(file), START_TIMEOUT, f"{file} written")
        self.address: str = found["address"]
        self.workers: dict[str, Proc] = {}
        self.client = Client(
            self.address, timeout=START_TIMEOUT, security=security, set_as_default=False
        )

    def start_worker(self, name: str, env: dict[str, str] | None = None) -> Proc:
        """Start worker ``name`` (``env`` added to its environment) and wait until it is
        registered."""
        argv = [str(DASK), "worker", self.address, *LOOPBACK_ONLY, *self.tls_options]
        argv += ["--nthreads", "1", "--local-directory", str(self.folder / name)]
        proc = self.tracker.spawn([*argv, "--no-nanny", "--name", name], env=env or {})
        self.workers[name] = proc
        wait_for(lambda: name in self.addresses(), START_TIMEOUT, f"worker {name} registered")
        return proc

    def addresses(self) -> dict[str, str]:
        """The registered workers: name -> address."""
        info = self.client.scheduler_info(n_workers=-1)["workers"]
        return {str(w["name"]): address for address, w in info.items()}

    def processing(self) -> dict[str, int]:
        """Per worker name, how many tasks the scheduler has given it that it has not
        finished."""
        names = {address: name for name, address in self.addresses().items()}
        return {names[a]: len(keys) for a, keys in self.client.processing().items() if a in names}

    def kill_worker(self, name: str) -> None:
        """SIGKILL worker ``name``; return when it is gone."""
        proc = self.workers.pop(name)
        proc.popen.kill()
        proc.wait_exit(STOP_TIMEOUT)

    def stop_worker(self, name: str) -> None:
        """SIGTERM worker ``name`` and wait until it has ended and left the scheduler."""
        proc = self.workers.pop(name)
        proc.popen.send_signal(signal.SIGTERM)
        proc.wait_exit(STOP_TIMEOUT)
        wait_for(lambda: name not in self.addresses(), STOP_TIMEOUT, f"worker {name} gone")

    def kill_scheduler(self) -> None:
        """SIGKILL the scheduler; return when it is gone (its workers stay, orphaned)."""
        self.scheduler.popen.kill()
        self.scheduler.wait_exit(STOP_TIMEOUT)

    def pids(self) -> list[int]:
        return [self.scheduler.pid, *(p.pid for p in self.workers.values())]

    def close(self) -> None:
        """End the workers, then the scheduler if it still runs (SIGTERM, each waited for)."""
        self.client.close()
        for name in list(self.workers):
            proc = self.workers.pop(name)
            proc.popen.send_signal(signal.SIGTERM)
            proc.wait_exit(STOP_TIMEOUT)
        if self.scheduler.popen.poll() is None:
            self.scheduler.popen.send_signal(signal.SIGTERM)
        self.scheduler.wait_exit(STOP_TIMEOUT)
