"""Campaign draws on a Dask distributed cluster: ``fleet campaign ... --scheduler ADDRESS``.

:class:`DaskRunner` is the :class:`orchestrator.campaign.DrawRunner` of a cluster. The draw is
the unit of work: one task per draw (:func:`fly_draw`, the scenario passed as its JSON text,
a few KB, parsed once per worker process), kept ``IN_FLIGHT_PER_THREAD`` per worker thread
ahead of the results, so that neither the client nor the scheduler holds a million tasks; the
results stream back in completion order to the campaign's ``collect`` (draw log, progress,
aggregation), as the local pool's do. A draw depends only on ``(scenario, seed, index, first)``
and the code, so the report is the local one byte for byte.

A worker that dies mid-draw loses nothing: the scheduler gives its draws to another worker
(up to ``distributed.scheduler.allowed-failures`` times per draw, then :class:`ClusterError`).
A lost scheduler loses the draws in flight: :class:`SchedulerLost`, one line naming it (the
client's own log of its reconnection is held back), and the campaign goes on with ``--resume``.
Every worker must run the code of this checkout: its :func:`code_digest` is checked before the
first draw (``client.run``) and again by each draw on the worker that flies it (a worker that
joins later), and a mismatch is a :class:`ClusterError` naming the worker. TLS: :class:`TlsFiles`
(``--tls-ca-file``, ``--tls-cert``, ``--tls-key``), else Dask's own configuration. README,
"Campaigns on a Dask cluster".
"""

from __future__ import annotations

import functools
import itertools
import json
import logging
import time
import uuid
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from distributed import Client, Future, Worker, as_completed, get_worker
from distributed.client import FutureCancelledError
from distributed.scheduler import KilledWorker
from distributed.security import Security

from agents.scenario import Scenario, parse_scenario
from orchestrator.campaign import ClusterError, OnResult
from orchestrator.campaign_log import code_digest
from orchestrator.campaign_runs import run_index

__all__ = [
    "DaskRunner",
    "SchedulerLost",
    "TlsFiles",
    "check_workers",
    "fly_draw",
    "worker_code",
    "worker_code_digest",
]

CONNECT_TIMEOUT_S = 30.0  # s to reach the scheduler
WORKER_WAIT_S = 60.0  # s for the first worker to join
IN_FLIGHT_PER_THREAD = 3  # draws submitted per worker thread ahead of the results
THREADS_REFRESH_S = 2.0  # s between two looks at the cluster's worker threads
LOST_SCHEDULER = "scheduler-connection-lost"  # the client's reason for the draws it cancels


@dataclass(frozen=True)
class TlsFiles:
    """The PEM files of a ``tls://`` scheduler's mutual TLS, as ``dask scheduler`` takes them:
    the CA that signed the cluster's certificates, this client's certificate and its key."""

    ca_file: Path
    cert: Path
    key: Path

    def security(self) -> Security:
        """Dask's :class:`Security` of this client (encryption required)."""
        return Security(
            tls_ca_file=str(self.ca_file),
            tls_client_cert=str(self.cert),
            tls_client_key=str(self.key),
            require_encryption=True,
        )


# ---- on the workers ---------------------------------------------------------------------------


@functools.cache
def worker_code_digest() -> str:
    """This process's :func:`code_digest`, computed once."""
    return code_digest()


def _worker_label(worker: Worker) -> str:
    """The worker's address, and its name when it has one of its own."""
    name = str(worker.name)
    return worker.address if name == worker.address else f"{worker.address} ({name})"


def worker_code(dask_worker: Worker) -> tuple[str, str]:
    """On a worker (``client.run`` passes it as ``dask_worker``): its label (address and
    name) and its code digest."""
    return _worker_label(dask_worker), worker_code_digest()


@functools.lru_cache(maxsize=4)
def _scenario(scenario_json: str, source: str) -> Scenario:
    return parse_scenario(json.loads(scenario_json), source)


def _mismatch(worker: str, found: str, code: str) -> str:
    return (
        f"worker {worker} runs other code (digest {found[:12]}, this checkout {code[:12]}):"
        " install the same version of the project on every worker"
    )


def fly_draw(
    scenario_json: str, source: str, seed: int, first: int, index: int, code: str
) -> tuple[dict[str, Any], float]:
    """On a worker: draw ``index`` of the campaign (:func:`run_index`) and its wall time (s),
    after checking that this worker runs the code whose digest is ``code``."""
    found = worker_code_digest()
    if found != code:
        raise ClusterError(_mismatch(_worker_label(get_worker()), found, code))
    scenario = _scenario(scenario_json, source)
    t0 = time.perf_counter()
    result = run_index(scenario, seed, index, first)
    return result, time.perf_counter() - t0


# ---- on the client ----------------------------------------------------------------------------


def check_workers(client: Client, code: str, wait_s: float = WORKER_WAIT_S) -> int:
    """Wait up to ``wait_s`` for a worker, check that every worker's code digest is ``code``
    and return the cluster's worker threads; :class:`ClusterError` names the workers that
    fail."""
    try:
        client.wait_for_workers(1, timeout=wait_s)
    except TimeoutError:
        raise ClusterError(
            f"no worker joined the scheduler {getattr(client.scheduler, 'address', '')}"
            f" within {wait_s:g} s"
            " (start some: dask worker SCHEDULER-ADDRESS --nthreads 1)"
        ) from None
    found = client.run(worker_code, on_error="return")
    problems = []
    for address, answer in sorted(found.items()):
        if isinstance(answer, BaseException):
            problems.append(
                f"worker {address} cannot run the campaign ({type(answer).__name__}: {answer}):"
                " is the project installed there?"
            )
        elif answer[1] != code:
            problems.append(_mismatch(answer[0], answer[1], code))
    if problems:
        raise ClusterError("; ".join(problems))
    return sum(client.nthreads().values())


class SchedulerLost(ClusterError):
    """The client lost the scheduler mid-campaign (it died, or the network to it): the draws
    in flight are gone with it, those received are logged."""

    def __init__(self, address: str) -> None:
        super().__init__(
            f"lost the Dask scheduler {address}; the draws so far are logged: go on with"
            " --resume against a running scheduler"
        )


def _outcome(future: Future[Any], index: int, address: str) -> tuple[dict[str, Any], float]:
    try:
        result: tuple[dict[str, Any], float] = future.result()
    except KilledWorker as exc:
        raise ClusterError(
            f"draw {index} was lost with every worker it was given to ({exc});"
            " the draws so far are logged: fix the workers and go on with --resume"
        ) from None
    except FutureCancelledError as exc:
        if exc.reason == LOST_SCHEDULER:
            raise SchedulerLost(address) from None
        raise ClusterError(
            f"draw {index} was cancelled at the scheduler {address} ({exc.reason});"
            " the draws so far are logged: go on with --resume"
        ) from None
    return result


class _ClientNotices(logging.Filter):
    """What of the client's log reaches stderr: its "Failed to reconnect to scheduler" never,
    and nothing once the scheduler is known lost (``lost``), while the client closes (the
    traceback of its reconnection, cancelled): :class:`SchedulerLost` is the one line."""

    def __init__(self) -> None:
        super().__init__()
        self.lost = False

    def filter(self, record: logging.LogRecord) -> bool:
        return not (self.lost or str(record.msg).startswith("Failed to reconnect to scheduler"))


class DaskRunner:
    """Flies a campaign's draws on the Dask scheduler at ``address`` (``tcp://host:port`` or
    ``tls://host:port``; ``tls``: its files, else Dask's configuration decides)."""

    def __init__(
        self,
        address: str,
        tls: TlsFiles | None = None,
        connect_timeout_s: float = CONNECT_TIMEOUT_S,
        worker_wait_s: float = WORKER_WAIT_S,
    ) -> None:
        self.address = address
        self.tls = tls
        self.connect_timeout_s = connect_timeout_s
        self.worker_wait_s = worker_wait_s

    def connect(self) -> Client:
        """A client of the scheduler; :class:`ClusterError` if it cannot be reached."""
        security = self.tls.security() if self.tls is not None else Security()
        if (
            self.address.startswith("tls://")
            and not security.get_tls_config_for_role("client")["ca_file"]
        ):
            raise ClusterError(
                f"{self.address} speaks TLS: give --tls-ca-file, --tls-cert and --tls-key, or"
                " set them in Dask's configuration (distributed.comm.tls.ca-file, .client.cert,"
                " .client.key)"
            )
        try:
            return Client(
                self.address,
                security=security,
                timeout=self.connect_timeout_s,
                set_as_default=False,
            )
        except (OSError, TimeoutError) as exc:
            raise ClusterError(f"cannot reach the Dask scheduler {self.address} ({exc})") from None

    def __call__(
        self, scenario: Scenario, seed: int, first: int, todo: Sequence[int], collect: OnResult
    ) -> int:
        """Fly draws ``todo`` on the cluster, each result to ``collect`` as it arrives;
        returns the worker threads found at the start."""
        logger = logging.getLogger("distributed.client")
        notices = _ClientNotices()
        logger.addFilter(notices)
        try:
            return self._fly(scenario, seed, first, todo, collect, notices)
        finally:
            logger.removeFilter(notices)

    def _fly(
        self,
        scenario: Scenario,
        seed: int,
        first: int,
        todo: Sequence[int],
        collect: OnResult,
        notices: _ClientNotices,
    ) -> int:
        code = code_digest()
        text = json.dumps(scenario.to_dict())
        token = uuid.uuid4().hex[:12]
        with self.connect() as client:
            threads = check_workers(client, code, self.worker_wait_s)
            queue: Iterator[int] = iter(todo)
            pending: dict[str, tuple[int, Future[Any]]] = {}  # task key -> draw index, its task
            running = as_completed(loop=client.loop)

            def top_up(target: int) -> None:
                for index in itertools.islice(queue, max(0, target - len(pending))):
                    key = f"fleet-draw-{token}-{index}"
                    args = (text, scenario.name, seed, first, index, code)
                    future = client.submit(fly_draw, *args, key=key)
                    running.add(future)
                    pending[key] = (index, future)

            current, looked = threads, time.monotonic()
            top_up(IN_FLIGHT_PER_THREAD * current)
            try:
                for future in running:
                    result, wall = _outcome(future, pending.pop(future.key)[0], self.address)
                    future.release()
                    collect(result, wall)
                    if time.monotonic() - looked >= THREADS_REFRESH_S:
                        current, looked = sum(client.nthreads().values()), time.monotonic()
                    top_up(IN_FLIGHT_PER_THREAD * max(1, current))
            except SchedulerLost:
                notices.lost = True
                raise
            except (OSError, TimeoutError) as exc:  # a call to a scheduler that went away
                if client.status != "running":
                    notices.lost = True
                    raise SchedulerLost(self.address) from exc
                raise
            finally:
                if pending and client.status == "running":
                    client.cancel([future for _, future in pending.values()])
        return threads
