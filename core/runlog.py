"""The run log: one MCAP file per run, JSON-schema channels readable in Foxglove.

Channels (topics): ``/procedure/events``, ``/stage/<name>/command``, ``/stage/<name>/state``,
``/light/<name>/state``, ``/sensor/<name>/readings``, ``/transport/<device>/bytes``,
``/device/<name>/events``, ``/analysis/<name>``, ``/run/point``, ``/verdict/measurement``, ``/verdict/run``
(:mod:`metrostand.verdict`). All are JSON but the sensors'
``readings``: one binary message per capture, message encoding ``metrostand.readings/1``, laid out as
:mod:`metrostand.readings` says, the sensor's channel descriptions in the channel's schema (docs/runlog.md:
reading them with the ``mcap`` library). A point's
readings are the captures whose header names its ``point``; logs written before generic readings
have ``/sensor/<name>/frames`` (JSON) and point records with their frames, and read the same.
Metadata ``run`` holds the seed,
parameters, software versions and the wall-clock epoch of the stand clock; attachments hold the
stand and procedure files. Log times are ``epoch + stand clock`` in ns.

The writer finishes a chunk and flushes the file after every completed point, so a run killed with
SIGKILL leaves every completed point on disk; with ``durable`` (stands on the wall clock: real or
emulated hardware) it also fsyncs then, so that a power cut does too; :class:`RunLogReader` reads such a truncated file up to
the truncation (``truncated`` tells), and :func:`recover` rewrites it as a well-formed MCAP.

Nothing is overwritten: a run log is created exclusively (an existing file is refused; with ``unique``
the name gets ``-2``, ``-3``, ... instead, atomically, so that runs started in the same second each get
their own file), and :meth:`RunLog.replace` moves a finished-enough copy over its original in one
``rename`` (a resume in place). :class:`RunLogReader` refuses what is not an MCAP file (empty, too
short, wrong magic) with a :class:`~metrostand.errors.UserError`; :meth:`RunLogReader.damage` names a
log without its end.
"""
from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Iterator

from .errors import UserError
from .readings import (MESSAGE_ENCODING, Channel, Reading, channels_of_schema, decode_capture, decode_header, legacy_readings,
                       schema_data)
from .records import PointRecord

MAGIC = b"\x89MCAP0\r\n"
"""The 8 bytes an MCAP file starts (and, complete, ends) with."""


def sha256_of(path: str | Path) -> str:
    """SHA-256 (hex) of a file's bytes (a run log, a certificate), read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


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


@dataclass(frozen=True)
class ChannelInfo:
    """How a topic is encoded: its message encoding and its schema record (name, encoding, data)."""

    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes


_dumps = json.JSONEncoder(separators=(",", ":"), allow_nan=True).encode


class RunLog:
    """Writes the MCAP run log. ``write(topic, obj, t_s)`` with ``t_s`` in seconds of the stand clock."""

    def __init__(self, path: str | Path, epoch_ns: int | None = None, durable: bool = False, unique: bool = False):
        from mcap.writer import CompressionType, Writer

        from . import __version__

        self.durable = durable
        self.path, self._file = create_exclusive(Path(path), unique)
        self._w = Writer(self._file, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        self._w.start(profile="", library=f"metrostand {__version__}")
        self.epoch_ns = time.time_ns() if epoch_ns is None else int(epoch_ns)
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self._channels: dict[str, int] = {}
        self._seq = 0
        self.closed = False

    def _channel(self, topic: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            name = schema_for(topic)
            if name in _ENCODING:
                raise ValueError(f"{topic}: describe the sensor's readings (describe_readings) before writing them")
            cid = self.register(topic, ChannelInfo("json", name, "jsonschema", json.dumps(SCHEMAS[name]).encode()))
        return cid

    def register(self, topic: str, info: ChannelInfo) -> int:
        """Register ``topic`` with its encoding and schema (done on first write for the JSON topics)."""
        key = (info.schema_name, info.schema_encoding, info.schema_data)
        sid = self._schemas.get(key)
        if sid is None:
            sid = self._schemas[key] = self._w.register_schema(info.schema_name, info.schema_encoding, info.schema_data)
        cid = self._channels[topic] = self._w.register_channel(topic, info.message_encoding, sid)
        return cid

    def describe_readings(self, topic: str, channels: list[Channel]) -> None:
        """Register a sensor's readings topic with its channels' descriptions as the schema."""
        if topic not in self._channels:
            self.register(topic, ChannelInfo(MESSAGE_ENCODING, "metrostand.Readings", MESSAGE_ENCODING, schema_data(channels)))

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

    def replace(self, target: Path) -> None:
        """Sync what is written so far to disk and rename this file over ``target`` in one step (a
        resume in place: ``target`` is, at every moment, either the original or this copy of it)."""
        self._w.flush()
        self._file.flush()
        os.fsync(self._file.fileno())
        os.replace(self.path, target)
        _sync_dir(target.parent)
        self.path = target

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._w.finish()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()


def create_exclusive(path: Path, unique: bool = False) -> tuple[Path, Any]:
    """Create ``path`` for writing, never over an existing file: refused (a UserError), or with ``unique``
    the first free ``<stem>-N<suffix>``; the check and the creation are one step (``open(..., "xb")``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    candidate = path
    for n in range(2, 10_000):
        try:
            return candidate, open(candidate, "xb")
        except FileExistsError:
            if not unique:
                raise UserError("exists already, and a run log is never overwritten", file=path,
                                hint="give another --out (or continue that run with --resume)") from None
            candidate = path.with_name(f"{path.stem}-{n}{path.suffix}")
    raise UserError("no free name left beside it", file=path, hint="give --out")


def _sync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (POSIX: fsync the directory)."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class RunLogReader:
    """Reads a run log, complete or truncated (a SIGKILLed run): everything up to the truncation.

    ``messages`` is the list of ``(topic, log_time_ns, data bytes)`` in file order; ``channels`` the
    encoding of each topic; ``metadata`` and ``attachments`` by name; ``truncated`` is True when the file
    did not end with a footer.
    """

    def __init__(self, path: str | Path):
        from mcap.records import Attachment, Footer, Message, Metadata, Schema
        from mcap.records import Channel as McapChannel
        from mcap.stream_reader import StreamReader

        self.path = Path(path)
        self.messages: list[tuple[str, int, bytes]] = []
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: dict[str, bytes] = {}
        self.truncated = True
        self.error = ""
        self.channels: dict[str, ChannelInfo] = {}
        self._described: dict[str, list[Channel]] = {}
        topics: dict[int, str] = {}
        schemas: dict[int, Schema] = {}
        self.damaged_at: int | None = None
        with open_mcap(self.path) as f:
            size, good = os.fstat(f.fileno()).st_size, len(MAGIC)  # good: where the record being read starts
            try:
                for rec in StreamReader(f, validate_crcs=True).records:
                    good = f.tell()
                    if isinstance(rec, Message):
                        self.messages.append((topics[rec.channel_id], rec.log_time, rec.data))
                    elif isinstance(rec, McapChannel):
                        topics[rec.id] = rec.topic
                        sc = schemas.get(rec.schema_id)
                        self.channels[rec.topic] = ChannelInfo(rec.message_encoding, sc.name if sc else "",
                                                               sc.encoding if sc else "", bytes(sc.data) if sc else b"")
                    elif isinstance(rec, Schema):
                        schemas[rec.id] = rec
                    elif isinstance(rec, Metadata):
                        self.metadata[rec.name] = dict(rec.metadata)
                    elif isinstance(rec, Attachment):
                        self.attachments[rec.name] = rec.data
                    elif isinstance(rec, Footer):
                        self.truncated = False
            except Exception as exc:  # noqa: BLE001 - a truncated tail ends the readable part, whatever breaks
                self.error = f"{type(exc).__name__}: {exc}"
                cause = _damage(f, good, size, exc)
                if cause is not None:
                    self.damaged_at, self.error = good, cause
            f.seek(-len(MAGIC), os.SEEK_END)
            if not self.truncated and f.read() != MAGIC:
                self.truncated, self.error = True, "no MCAP magic after the footer"

    def iter_topic(self, topic: str) -> Iterator[dict[str, Any]]:
        for t, _, data in self.messages:
            if t == topic:
                yield json.loads(data)

    def readings(self, topic: str, data: bytes) -> tuple[dict[str, Any], list[Channel], list[Reading]]:
        """``(header, channels, readings)`` of a message of a sensor's readings ``topic``."""
        channels = self._described.get(topic)
        if channels is None:
            channels = self._described[topic] = channels_of_schema(self.channels[topic].schema_data)
        head, readings = decode_capture(data, channels)
        return head, channels, readings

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
            head, _, readings = self.readings(topic, data)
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

    def require_run(self) -> dict[str, Any]:
        """The ``run`` metadata of a metrostand run log with its stand and procedure attached (else a UserError;
        a damaged log, :meth:`damage`, is one too: nothing of it is used)."""
        if self.damaged_at is not None:
            raise self.damage()  # type: ignore[misc]
        info = self.run_info()
        if not info or not {"stand", "procedure"} <= set(self.attachments):
            if self.truncated:
                raise UserError("ends before its run header was written (the run was interrupted at its start?)",
                                file=self.path, hint="nothing of it can be used: start the run again")
            raise UserError("is an MCAP file but not a metrostand run log (no run metadata, stand or procedure)",
                            file=self.path, hint="give a run log written by `metrostand run`")
        return info

    def verdict(self) -> dict[str, Any] | None:
        """The run's verdict (its last ``/verdict/run`` record: outcome, unit under test, steps, measurements,
        :mod:`metrostand.verdict`), None for a log written before verdicts or ended before its teardown."""
        records = list(self.iter_topic("/verdict/run"))
        return records[-1] if records else None

    def planned_points(self) -> int | None:
        """The number of points the (last) run planned, from its ``run_start`` event."""
        starts = [e.get("points") for e in self.iter_topic("/procedure/events") if e.get("event") == "run_start"]
        return starts[-1] if starts else None

    def damage(self) -> UserError | None:
        """A log without its end, as the error to raise or the warning to print; None when it ends properly.
        A damaged log (``damaged_at``: a record that is all in the file, or a file that ends as a complete one
        does, fails its CRC, decompression or parsing) is told from one that simply ends early (a killed run)."""
        if self.damaged_at is not None:
            return UserError(f"damaged at byte {self.damaged_at} ({self.error})", file=self.path,
                             hint=f"the {self.point_count()} points before it read, the rest does not, so it is not used: "
                                  "restore the log from the archive (or another copy of it)")
        if not self.truncated:
            return None
        why = "" if self.error.startswith(("EndOfFile", "error:")) or not self.error else f"; unreadable after that: {self.error}"
        return UserError(f"ends after point {self.point_count()} (the run was interrupted?{why})", file=self.path,
                         hint=f"`metrostand recover {self.path}` or `metrostand run … --resume {self.path}`")

    def partial(self) -> UserError | None:
        """:meth:`damage`, or a complete file holding fewer points than its run planned (aborted, fault)."""
        damage = self.damage()
        planned, n = self.planned_points(), self.point_count()
        if damage is not None or planned is None or n >= planned:
            return damage
        ends = [e.get("status") for e in self.iter_topic("/procedure/events") if e.get("event") == "teardown"]
        return UserError(f"holds {n} of the {planned} points its run planned (the run ended: {ends[-1] if ends else '?'})",
                         file=self.path, hint=f"`metrostand run … --resume {self.path}` completes it")

    def point_count(self) -> int:
        """The number of completed points (without decoding their readings)."""
        return sum(1 for t, _, _ in self.messages if t == "/run/point")

    def prefix_through_last_point(self) -> list[tuple[str, int, bytes]]:
        """The messages up to and including the last completed point's record (what a resume keeps)."""
        last = max((i for i, (t, _, _) in enumerate(self.messages) if t == "/run/point"), default=-1)
        return self.messages[: last + 1]


def _damage(f: BinaryIO, start: int, size: int, exc: Exception) -> str | None:
    """Why reading the record at byte ``start`` of a file of ``size`` bytes failed with ``exc``, when the file is
    damaged (a CRC; a record wholly in the file; a file that ends with the MCAP magic, as a complete one does),
    None when it was cut short."""
    from mcap.opcode import Opcode
    from mcap.stream_reader import CRCValidationError

    f.seek(start)
    head = f.read(9)  # opcode, record length (uint64 LE)
    what = "chunk" if head[:1] == bytes([Opcode.CHUNK]) else "record"
    if isinstance(exc, CRCValidationError):
        return f"{'chunk' if what == 'chunk' else type(exc.record).__name__} CRC mismatch"
    f.seek(max(size - len(MAGIC), 0))
    whole = len(head) == 9 and start + 9 + int.from_bytes(head[1:], "little") <= size
    if f.read() != MAGIC and not whole:
        return None
    return f"{'a chunk that does not decompress or parse' if what == 'chunk' else 'an unreadable record'}: {type(exc).__name__}"


def open_mcap(path: Path) -> BinaryIO:
    """``path`` opened for reading (binary), after checking that it exists and starts with the MCAP magic (else a
    UserError saying what it is): every read of a run log opens it with this, a plugin reading one its own way too."""
    hint = "give a run log written by `metrostand run` (an .mcap file)"
    try:
        f = open(path, "rb")
    except FileNotFoundError:
        raise UserError("no such file", file=path, hint=hint) from None
    except IsADirectoryError:
        raise UserError("is a folder, not a run log", file=path, hint=hint) from None
    except OSError as exc:
        raise UserError(f"cannot be read ({exc.strerror})", file=path, hint=hint) from None
    head = f.read(len(MAGIC))
    if head != MAGIC:
        f.close()
        if not head:
            raise UserError("is empty (0 bytes), not an MCAP run log", file=path, hint=hint)
        kind = "text" if all(32 <= b < 127 or b in b"\t\r\n" for b in head) else "binary data"
        raise UserError(f"is not an MCAP file ({kind} without the MCAP magic{', ' + str(len(head)) + ' bytes' if len(head) < len(MAGIC) else ''})",
                        file=path, hint=hint)
    f.seek(0)
    return f


def read_attachment(path: str | Path, name: str) -> bytes | None:
    """The attachment ``name`` of a run log (the engine writes the stand and procedure files at its start, so
    this reads the file only up to them); None when the file holds none (or is not an MCAP file)."""
    from mcap.records import Attachment
    from mcap.stream_reader import StreamReader

    try:
        with open_mcap(Path(path)) as f:
            for rec in StreamReader(f).records:
                if isinstance(rec, Attachment) and rec.name == name:
                    return bytes(rec.data)
    except Exception:  # noqa: BLE001 - unreadable or damaged: the command's own reader says why
        return None
    return None


def copy_header(reader: RunLogReader, log: RunLog) -> None:
    """Copy metadata, attachments and the encodings of the non-JSON topics (sensors' readings) of ``reader`` into ``log``."""
    for topic, info in reader.channels.items():
        if info.message_encoding != "json":
            log.register(topic, info)
    for name, data in reader.metadata.items():
        log.metadata(name, data)
    for name, data in reader.attachments.items():
        log.attach(name, data)


def recover(path: str | Path, out: str | Path) -> RunLogReader:
    """Rewrite a (truncated) run log as a well-formed MCAP holding everything readable; returns the reader."""
    reader = RunLogReader(path)
    log = RunLog(out, epoch_ns=reader.require_run().get("epoch_ns"))
    copy_header(reader, log)
    for topic, t_ns, data in reader.messages:
        log.write_raw(topic, data, t_ns)
    log.close()
    return reader
