"""The run log: one MCAP file per run, JSON-schema channels readable in Foxglove.

Channels (topics): ``/procedure/events``, ``/stage/<name>/command``, ``/stage/<name>/state``,
``/light/<name>/state``, ``/sensor/<name>/readings``, ``/transport/<device>/bytes``,
``/device/<name>/events``, ``/analysis/<name>``, ``/run/point``. All are JSON but the sensors'
``readings``: one binary message per capture, message encoding ``metrostand.readings/1``, laid out as
:mod:`metrostand.readings` says (docs/runlog.md: reading them with the ``mcap`` library). A point's
readings are the captures whose header names its ``point``; logs written before generic readings
have ``/sensor/<name>/frames`` (JSON) and point records with their frames, and read the same.
Metadata ``run`` holds the seed,
parameters, software versions and the wall-clock epoch of the stand clock; attachments hold the
stand and procedure files. Log times are ``epoch + stand clock`` in ns.

The writer finishes a chunk and flushes the file after every completed point, so a run killed with
SIGKILL leaves every completed point on disk; with ``durable`` (stands on the wall clock: real or
emulated hardware) it also fsyncs then, so that a power cut does too; :class:`RunLogReader` reads such a truncated file up to
the truncation (``truncated`` tells), and :func:`recover` rewrites it as a well-formed MCAP.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any, Iterator

from .readings import MESSAGE_ENCODING, Reading, decode_capture, decode_header, legacy_readings
from .records import PointRecord

_LOOSE = {"type": "object"}
SCHEMAS: dict[str, dict[str, Any]] = {
    "metrostand.Event": {"type": "object", "properties": {"event": {"type": "string"}, "step_path": {"type": "string"}}},
    "metrostand.StageCommand": {"type": "object", "properties": {"op": {"type": "string"}, "targets": _LOOSE,
                                                                 "step_path": {"type": "string"}, "point": {"type": ["integer", "null"]}}},
    "metrostand.StageState": {"type": "object", "properties": {"angles_deg": _LOOSE, "on_target": {"type": "boolean"}}},
    "metrostand.LightState": {"type": "object", "properties": {"on": {"type": "boolean"}, "level": {"type": "number"}}},
    "metrostand.Readings": {"description": "binary, metrostand.readings/1: uint32 LE header length, JSON header "
                            "{op, n, step_path, point, channels, blocks}, then per block little-endian arrays (metrostand.readings)",
                            "type": "object", "properties": {"op": {"const": "capture"}, "n": {"type": "integer"},
                                                             "channels": {"type": "array"}, "blocks": {"type": "array"}}},
    "metrostand.TransportBytes": {"type": "object", "properties": {"dir": {"enum": ["tx", "rx"]}, "hex": {"type": "string"}}},
    "metrostand.DeviceEvent": {"type": "object", "properties": {"kind": {"type": "string"}, "fields": _LOOSE}},
    "metrostand.Analysis": _LOOSE,
    "metrostand.Point": {"type": "object", "properties": {"seq": {"type": "integer"}, "tags": _LOOSE, "angles_deg": _LOOSE}},
}


_BY_KIND = {("stage", "command"): "metrostand.StageCommand", ("stage", "state"): "metrostand.StageState",
            ("light", "state"): "metrostand.LightState", ("sensor", "readings"): "metrostand.Readings",
            ("transport", "bytes"): "metrostand.TransportBytes", ("device", "events"): "metrostand.DeviceEvent",
            ("procedure", "events"): "metrostand.Event", ("run", "point"): "metrostand.Point"}


def schema_for(topic: str) -> str:
    """The schema name of a topic (``/analysis/<name>`` and unknown topics: a loose object)."""
    parts = topic.strip("/").split("/")
    return _BY_KIND.get((parts[0], parts[-1]), "metrostand.Analysis")


_ENCODING = {"metrostand.Readings": MESSAGE_ENCODING}


_dumps = json.JSONEncoder(separators=(",", ":"), allow_nan=True).encode


class RunLog:
    """Writes the MCAP run log. ``write(topic, obj, t_s)`` with ``t_s`` in seconds of the stand clock."""

    def __init__(self, path: str | Path, epoch_ns: int | None = None, durable: bool = False):
        from mcap.writer import CompressionType, Writer

        from . import __version__

        self.path = Path(path)
        self.durable = durable
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        self._w = Writer(self._file, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        self._w.start(profile="", library=f"metrostand {__version__}")
        self.epoch_ns = time.time_ns() if epoch_ns is None else int(epoch_ns)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq = 0
        self.closed = False

    def _channel(self, topic: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            name = schema_for(topic)
            sid = self._schemas.get(name)
            if sid is None:
                sid = self._schemas[name] = self._w.register_schema(name, "jsonschema", json.dumps(SCHEMAS[name]).encode())
            cid = self._channels[topic] = self._w.register_channel(topic, _ENCODING.get(name, "json"), sid)
        return cid

    def write(self, topic: str, obj: Any, t_s: float = 0.0) -> None:
        ns = self.epoch_ns + int(t_s * 1e9)
        self._seq += 1
        self._w.add_message(self._channel(topic), ns, _dumps(obj).encode(), ns, self._seq)

    def write_bytes(self, topic: str, data: bytes, t_s: float = 0.0) -> None:
        """An already encoded message (a sensor's readings) at ``t_s`` of the stand clock."""
        self.write_raw(topic, data, self.epoch_ns + int(t_s * 1e9))

    def write_raw(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Copy an already encoded message (resume, recover)."""
        self._seq += 1
        self._w.add_message(self._channel(topic), log_time_ns, data, log_time_ns, self._seq)

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self._w.add_metadata(name, data)

    def attach(self, name: str, data: bytes, media_type: str = "application/yaml") -> None:
        self._w.add_attachment(self.epoch_ns, self.epoch_ns, name, media_type, data)

    def flush(self) -> None:
        """Finish the chunk in progress and hand everything to the OS (survives SIGKILL of this process);
        when ``durable``, also to the disk (survives a power cut)."""
        self._w.flush()
        if self.durable:
            self._file.flush()
            os.fsync(self._file.fileno())

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._w.finish()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()


class RunLogReader:
    """Reads a run log, complete or truncated (a SIGKILLed run): everything up to the truncation.

    ``messages`` is the list of ``(topic, log_time_ns, data bytes)`` in file order; ``metadata`` and
    ``attachments`` by name; ``truncated`` is True when the file did not end with a footer.
    """

    def __init__(self, path: str | Path):
        from mcap.records import Attachment, Channel, Footer, Message, Metadata
        from mcap.stream_reader import StreamReader

        self.path = Path(path)
        self.messages: list[tuple[str, int, bytes]] = []
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: dict[str, bytes] = {}
        self.truncated = True
        self.error = ""
        topics: dict[int, str] = {}
        with open(self.path, "rb") as f:
            try:
                for rec in StreamReader(f).records:
                    if isinstance(rec, Message):
                        self.messages.append((topics[rec.channel_id], rec.log_time, rec.data))
                    elif isinstance(rec, Channel):
                        topics[rec.id] = rec.topic
                    elif isinstance(rec, Metadata):
                        self.metadata[rec.name] = dict(rec.metadata)
                    elif isinstance(rec, Attachment):
                        self.attachments[rec.name] = rec.data
                    elif isinstance(rec, Footer):
                        self.truncated = False
            except Exception as exc:  # noqa: BLE001 - a truncated tail ends the readable part, whatever breaks
                self.error = f"{type(exc).__name__}: {exc}"

    def iter_topic(self, topic: str) -> Iterator[dict[str, Any]]:
        for t, _, data in self.messages:
            if t == topic:
                yield json.loads(data)

    def topics(self) -> list[str]:
        return list(dict.fromkeys(t for t, _, _ in self.messages))

    def points(self) -> list[PointRecord]:
        """Every completed point, in run order, with its readings (the captures made during it)."""
        by_point: dict[int, list[Reading]] = {}
        legacy: dict[int, list[dict[str, Any]]] = {}
        for topic, _, data in self.messages:
            if topic == "/run/point":
                continue
            parts = topic.strip("/").split("/")
            if parts[0] != "sensor" or len(parts) != 3 or parts[2] != "readings":
                continue
            if decode_header(data).get("point") is None:
                continue
            head, _, readings = decode_capture(data)
            for r in readings:
                r.device = parts[1]
            by_point.setdefault(head["point"], []).extend(readings)
        records = list(self.iter_topic("/run/point"))
        for d in records:
            if "frames" in d:  # written before generic readings: the point record holds its frames
                legacy[d["seq"]] = [d["frames"]]
        if legacy:
            _, converted = legacy_readings(b for blocks in legacy.values() for b in blocks)
            for seq, readings in zip(legacy, converted):
                by_point[seq] = readings
        return [PointRecord.from_json(d, by_point.get(d["seq"])) for d in records]

    def run_info(self) -> dict[str, Any]:
        """The ``run`` metadata, JSON values decoded (seed, parameters, versions, epoch)."""
        return {k: json.loads(v) for k, v in self.metadata.get("run", {}).items()}

    def prefix_through_last_point(self) -> list[tuple[str, int, bytes]]:
        """The messages up to and including the last completed point's record (what a resume keeps)."""
        last = max((i for i, (t, _, _) in enumerate(self.messages) if t == "/run/point"), default=-1)
        return self.messages[: last + 1]


def copy_header(reader: RunLogReader, log: RunLog) -> None:
    """Copy metadata and attachments of ``reader`` into ``log``."""
    for name, data in reader.metadata.items():
        log.metadata(name, data)
    for name, data in reader.attachments.items():
        log.attach(name, data)


def recover(path: str | Path, out: str | Path) -> RunLogReader:
    """Rewrite a (truncated) run log as a well-formed MCAP holding everything readable; returns the reader."""
    reader = RunLogReader(path)
    log = RunLog(out, epoch_ns=reader.run_info().get("epoch_ns"))
    copy_header(reader, log)
    for topic, t_ns, data in reader.messages:
        log.write_raw(topic, data, t_ns)
    log.close()
    return reader
