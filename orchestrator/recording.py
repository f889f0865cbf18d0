"""``recording.mcap``: the file side of ``--record`` (the ``mcap`` package, extra ``record``).

:class:`McapFile` writes JSON messages on the channels of
:mod:`orchestrator.recording_schemas`, registering each channel and its schema on first use;
messages go into zstd chunks, and :meth:`McapFile.flush` closes the chunk in progress and hands
everything to the OS, so a writer that dies leaves a file readable up to its last flush.
:class:`Transitions` turns a vehicle's telemetry into the ``mode`` and ``detection`` events of
``/events``; :func:`read_messages` reads a file back, also one whose writer died. Times are
integer ns; which clock: ``docs/recording.md``, "Time".
"""

from __future__ import annotations

import json
import os
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from orchestrator.recording_schemas import schema_bytes

if TYPE_CHECKING:
    from mcap.writer import Writer

__all__ = [
    "INSTALL_HINT",
    "RECORDING_FILE",
    "McapFile",
    "Recorded",
    "Transitions",
    "mcap_missing",
    "read_messages",
    "seconds_ns",
]

RECORDING_FILE = "recording.mcap"
INSTALL_HINT = "pip install '.[record]'"
CHUNK_BYTES = 256 * 1024
"""Uncompressed bytes after which a chunk is closed even between two flushes."""


def mcap_missing() -> str | None:
    """Why ``--record`` cannot work here (the ``mcap`` package is missing), or None."""
    try:
        import mcap.writer  # noqa: F401
    except ImportError:
        return f"--record needs the mcap package: {INSTALL_HINT}"
    return None


def seconds_ns(seconds: float) -> int:
    """``seconds`` as integer ns (an MCAP time), never negative."""
    return max(0, round(seconds * 1e9))


class McapFile:
    """One MCAP file being written from one thread (see the module docstring).

    ``counts``: messages written per topic; ``written`` bytes of JSON messages."""

    def __init__(self, path: Path) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self._fh = self.path.open("wb")
        self._writer: Writer = Writer(
            self._fh, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD
        )
        self._writer.start(profile="", library="drhc-fleet")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self.closed = False

    def _channel(self, topic: str, schema: str) -> int:
        channel = self._channels.get(topic)
        if channel is None:
            sid = self._schemas.get(schema)
            if sid is None:
                sid = self._schemas[schema] = self._writer.register_schema(
                    name=schema, encoding="jsonschema", data=schema_bytes(schema)
                )
            channel = self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=sid
            )
        return channel

    def write(
        self,
        topic: str,
        schema: str,
        message: Mapping[str, Any],
        log_ns: int,
        publish_ns: int | None = None,
        sequence: int | None = None,
    ) -> None:
        """Add ``message`` on ``topic`` (schema ``schema`` of
        :data:`orchestrator.recording_schemas.SCHEMAS`), received at ``log_ns``, stamped by its
        sender at ``publish_ns`` (default ``log_ns``); ``sequence`` defaults to the topic's
        count."""
        channel = self._channel(topic, schema)
        count = self.counts.get(topic, 0)
        data = json.dumps(message, separators=(",", ":"), allow_nan=False).encode("utf-8")
        self._writer.add_message(
            channel_id=channel,
            log_time=max(0, int(log_ns)),
            data=data,
            publish_time=max(0, int(log_ns if publish_ns is None else publish_ns)),
            sequence=(count if sequence is None else sequence) & 0xFFFFFFFF,
        )
        self.counts[topic] = count + 1

    def metadata(self, name: str, data: Mapping[str, object]) -> None:
        """A metadata record ``name`` (values written as strings)."""
        self._writer.add_metadata(name, {k: str(v) for k, v in data.items()})

    def flush(self) -> None:
        """Close the chunk in progress and hand everything written to the OS."""
        self._writer.flush()  # type: ignore[no-untyped-call]

    def close(self) -> None:
        """Write the summary and the footer, ``fsync`` and close (idempotent)."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()  # type: ignore[no-untyped-call]
            self._fh.flush()
            os.fsync(self._fh.fileno())
        finally:
            self._fh.close()


_NORMAL: dict[str, Any] = {
    "mode": "normal",
    "faulty_neighbours": [],
    "lost_neighbours": [],
    "fast_ok": True,
}


class Transitions:
    """The ``/events`` a vehicle's telemetry rows imply, one vehicle's rows in order: ``mode``
    when its mode changes, ``detection`` when its ``V_F``, its lost set or its own fast-channel
    verdict does. A vehicle's first row is compared with a normal vehicle's."""

    def __init__(self) -> None:
        self._last: dict[int, dict[str, Any]] = {}

    def events(self, row: Mapping[str, Any]) -> list[dict[str, Any]]:
        """The events of the JSON telemetry ``row`` (:func:`orchestrator.results.telemetry_row`)."""
        vid = int(row["vehicle"])
        now = {key: row.get(key) for key in _NORMAL}
        before = self._last.get(vid, _NORMAL)
        self._last[vid] = now
        head = {"t": row["t"], "step": row["step"], "vehicle": vid, "source": "telemetry"}
        out: list[dict[str, Any]] = []
        if now["mode"] != before["mode"]:
            out.append({**head, "kind": "mode", "mode": now["mode"], "previous": before["mode"]})
        if any(now[key] != before[key] for key in ("faulty_neighbours", "lost_neighbours")) or (
            now["fast_ok"] != before["fast_ok"]
        ):
            out.append(
                {
                    **head,
                    "kind": "detection",
                    "faulty_neighbours": list(now["faulty_neighbours"] or []),
                    "lost_neighbours": list(now["lost_neighbours"] or []),
                    "fast_ok": bool(now["fast_ok"]),
                }
            )
        return out


@dataclass(frozen=True, slots=True)
class Recorded:
    """One message read back: its topic, times (ns), sequence and decoded JSON."""

    topic: str
    log_time: int
    publish_time: int
    sequence: int
    message: dict[str, Any]


def read_messages(path: Path) -> tuple[list[Recorded], bool]:
    """Every message of the MCAP file ``path`` in file order, and whether the file was
    finished (it has its summary and footer). A file whose writer died is read from the start
    up to its last complete chunk (a chunk cut short is left out)."""
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader

    out: list[Recorded] = []
    finished = False
    with Path(path).open("rb") as fh:
        reader = NonSeekingReader(fh)
        try:
            for _, channel, msg in reader.iter_messages(log_time_order=False):
                data = json.loads(msg.data)
                out.append(
                    Recorded(channel.topic, msg.log_time, msg.publish_time, msg.sequence, data)
                )
            finished = True
        except (McapError, EOFError, ValueError, struct.error):
            pass  # the end of what a dead writer flushed
    return out, finished
