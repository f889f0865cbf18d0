"""What the recording tests share: a finished ``recording.mcap`` read back with the ``mcap``
reader (``mcap.reader.make_reader``), and a check of a message against its JSON schema (the
subset the schemas of orchestrator/recording_schemas.py use)."""

from __future__ import annotations

import json
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from orchestrator.recording_schemas import SCHEMAS

_TYPES: dict[str, tuple[type, ...]] = {
    "number": (int, float),
    "integer": (int,),
    "string": (str,),
    "boolean": (bool,),
    "array": (list,),
    "object": (dict,),
    "null": (type(None),),
}


def _fits(value: Any, kind: str) -> bool:
    if isinstance(value, bool) and kind in ("number", "integer"):
        return False  # JSON has no bool among its numbers
    return isinstance(value, _TYPES[kind])


def schema_problems(value: Any, schema: dict[str, Any], where: str = "$") -> list[str]:
    """Why ``value`` does not fit ``schema`` (type, required, properties, patternProperties,
    items); empty when it fits."""
    kinds = schema.get("type")
    if kinds is not None:
        names = [kinds] if isinstance(kinds, str) else list(kinds)
        if not any(_fits(value, k) for k in names):
            return [f"{where}: {value!r} is not {names}"]
    problems: list[str] = []
    if isinstance(value, dict):
        for name in schema.get("required", ()):
            if name not in value:
                problems.append(f"{where}: lacks {name}")
        props = schema.get("properties", {})
        patterns = schema.get("patternProperties", {})
        for name, item in value.items():
            sub = props.get(name)
            if sub is None:
                sub = next((s for p, s in patterns.items() if re.search(p, name)), None)
            if sub is None:
                problems.append(f"{where}: {name} is in no schema property")
                continue
            problems += schema_problems(item, sub, f"{where}.{name}")
    if isinstance(value, list) and "items" in schema:
        for n, item in enumerate(value):
            problems += schema_problems(item, schema["items"], f"{where}[{n}]")
    return problems


@dataclass
class Recording:
    """A finished recording read back: per topic its messages (decoded JSON), log and publish
    times (ns) and sequences, in log-time order; its schemas and channels."""

    messages: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    log_times: dict[str, list[int]] = field(default_factory=dict)
    publish_times: dict[str, list[int]] = field(default_factory=dict)
    sequences: dict[str, list[int]] = field(default_factory=dict)
    schema_of: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    encodings: set[tuple[str, str]] = field(default_factory=set)  # (message, schema) encodings
    statistics: dict[str, int] = field(default_factory=dict)  # topic -> count of the summary
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)

    def counts(self) -> Counter[str]:
        return Counter({topic: len(msgs) for topic, msgs in self.messages.items()})


def read_recording(path: Path) -> Recording:
    """``path`` read with ``mcap.reader.make_reader`` (a finished file: summary and index);
    every message checked against its channel's schema."""
    from mcap.reader import make_reader

    out = Recording()
    with path.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None, "no summary: unfinished"
        for cid, channel in summary.channels.items():
            out.statistics[channel.topic] = summary.statistics.channel_message_counts.get(cid, 0)
        for schema, channel, msg in reader.iter_messages():
            assert schema is not None, channel.topic
            data = json.loads(msg.data)
            problems = schema_problems(data, json.loads(schema.data))
            assert not problems, (channel.topic, problems)
            assert json.loads(schema.data) == SCHEMAS[schema.name]
            out.schema_of[channel.topic] = schema.name
            out.encodings.add((channel.message_encoding, schema.encoding))
            out.messages.setdefault(channel.topic, []).append(data)
            out.log_times.setdefault(channel.topic, []).append(msg.log_time)
            out.publish_times.setdefault(channel.topic, []).append(msg.publish_time)
            out.sequences.setdefault(channel.topic, []).append(msg.sequence)
        for meta in reader.iter_metadata():
            out.metadata[meta.name] = dict(meta.metadata)
    return out
