"""Generic sensor readings: what a sensor says it returns (:class:`Channel`) and what it returns (:class:`Reading`).

Modelled on bluesky's ``describe()``/``read()``: a sensor's ``describe()`` lists its channels (name,
unit, per-sample shape, numpy dtype, optional column names of the last axis); ``capture(n)`` returns
``n`` samples as one or more :class:`Reading` blocks, each with its sample times (s, stand or device
clock) and, per channel, a named array whose first axis is the sample axis. A channel whose shape
starts with ``None`` is *ragged*: a variable number of rows per sample (its value in a block is a
list of ``n`` arrays of shape ``(rows_i, *shape[1:])``).

The run log stores the readings of each capture as one binary message (:func:`encode_capture`,
layout below), little-endian; the sensor's channel descriptions are its MCAP channel's schema
(:func:`schema_data`, once per sensor), so that any sensor's data is logged compactly and decoded from
its description alone::

    uint32 LE   H: length of the header
    H bytes     UTF-8 JSON header: {"op": "capture", "n": requested samples, "step_path", "point",
                "blocks": [{"n": k, "counter": bool} or {"n": k, "counter0": c}, ...]}
    per block, in order:
      float64 × k           sample times t_s
      int64 × k             sample counters, when the block's "counter" is true ("counter0": the
                            counters are c, c+1, ..., c+k-1 and not stored; neither: no counters)
      per channel, in the order of the schema's "channels":
        fixed shape:  dtype × k·prod(shape), C order
        ragged:       uint32 × k row counts, then dtype × sum(counts)·prod(shape[1:])
"""
from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

import numpy as np

_U32 = struct.Struct("<I")
MESSAGE_ENCODING = "metrostand.readings/1"


@dataclass(frozen=True)
class Channel:
    """One channel of a sensor: ``shape`` of one sample (``None`` first: ragged rows), numpy ``dtype``
    (``"<f8"``, ``"<f4"``, ``"<i4"``, ...), ``unit`` of its values, ``columns`` naming the last axis."""

    name: str
    dtype: str = "<f8"
    shape: tuple[int | None, ...] = ()
    unit: str = ""
    columns: tuple[str, ...] = ()
    description: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "shape", tuple(self.shape))
        object.__setattr__(self, "columns", tuple(self.columns))
        object.__setattr__(self, "dtype", np.dtype(self.dtype).newbyteorder("<").str)
        if any(s is None for s in self.shape[1:]):
            raise ValueError(f"channel {self.name!r}: only the first axis of a shape may be variable (None), got {self.shape}")
        if self.columns and (not self.shape or self.shape[-1] != len(self.columns)):
            raise ValueError(f"channel {self.name!r}: {len(self.columns)} columns for shape {self.shape}")

    @property
    def ragged(self) -> bool:
        return bool(self.shape) and self.shape[0] is None

    @property
    def row_shape(self) -> tuple[int, ...]:
        """Shape of one row (ragged) or one sample (fixed)."""
        return tuple(self.shape[1:]) if self.ragged else tuple(self.shape)  # type: ignore[arg-type]

    def as_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {"name": self.name, "dtype": self.dtype, "shape": list(self.shape), "unit": self.unit}
        if self.columns:
            d["columns"] = list(self.columns)
        if self.description:
            d["description"] = self.description
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Channel:
        return cls(d["name"], d["dtype"], tuple(d.get("shape", ())), d.get("unit", ""), tuple(d.get("columns", ())),
                   d.get("description", ""))


@dataclass
class Reading:
    """A block of ``n`` samples of one sensor: times ``t_s`` (n,) in s, optional ``counter`` (n,), and
    ``values`` by channel name (fixed: array ``(n, *shape)``; ragged: list of ``n`` arrays). ``device``
    is the stand's name of the sensor (set by the runner)."""

    t_s: np.ndarray
    values: dict[str, Any]
    counter: np.ndarray | None = None
    device: str = ""

    def __post_init__(self) -> None:
        self.t_s = np.asarray(self.t_s, dtype=np.float64).reshape(-1)
        if self.counter is not None:
            self.counter = np.asarray(self.counter, dtype=np.int64).reshape(-1)

    def __len__(self) -> int:
        return len(self.t_s)


def conform(reading: Reading, channels: Sequence[Channel], device: str = "") -> Reading:
    """``reading`` with every value cast to its channel's dtype and checked against its shape (raises ``ValueError``
    naming the channel: a sensor whose data does not match its ``describe()``, values that are no numbers, a reading
    whose every float value is NaN: no measurement at all). ``device``: the sensor's stand name, for the reading."""
    n = len(reading)
    if reading.counter is not None and len(reading.counter) != n:
        raise ValueError(f"{len(reading.counter)} counters for {n} samples")
    names = {c.name for c in channels}
    extra = set(reading.values) - names
    if extra:
        raise ValueError(f"channel(s) {', '.join(sorted(extra))} not in the sensor's describe() ({', '.join(sorted(names))})")
    values: dict[str, Any] = {}
    for c in channels:
        if c.name not in reading.values:
            raise ValueError(f"a reading lacks channel {c.name!r} of its describe()")
        v = reading.values[c.name]
        try:
            if c.ragged:
                if len(v) != n:
                    raise ValueError(f"channel {c.name!r} has {len(v)} samples, the block {n}")
                values[c.name] = [np.asarray(a, dtype=c.dtype).reshape((-1, *c.row_shape)) for a in v]
            else:
                a = np.asarray(v, dtype=c.dtype)
                if a.shape != (n, *c.shape):
                    raise ValueError(f"channel {c.name!r} has shape {a.shape}, its describe() says {(n, *c.shape)}")
                values[c.name] = a
        except (TypeError, ValueError) as exc:
            text = str(exc)
            raise ValueError(text if c.name in text else f"channel {c.name!r}: values that are no {np.dtype(c.dtype).name} "
                             f"numbers ({text})") from None
    floats = [c.name for c in channels if not c.ragged and values[c.name].dtype.kind == "f" and values[c.name].size]
    if floats and all(np.isnan(values[name]).all() for name in floats):
        raise ValueError(f"every value of channel(s) {', '.join(map(repr, floats))} is NaN: the reading holds no measurement")
    return Reading(reading.t_s, values, reading.counter, device)


def schema_data(channels: Sequence[Channel]) -> bytes:
    """The schema of a sensor's readings messages: its channel descriptions and the layout, as JSON."""
    return json.dumps({"layout": "metrostand.readings/1 (docs/runlog.md)", "channels": [c.as_json() for c in channels]},
                      separators=(",", ":")).encode()


def channels_of_schema(data: bytes) -> list[Channel]:
    return [Channel.from_json(c) for c in json.loads(data)["channels"]]


def _block(r: Reading) -> dict[str, Any]:
    """A block's header entry: consecutive counters are given by their first value only."""
    c = r.counter
    if c is None:
        return {"n": len(r), "counter": False}
    if len(c) and bool(np.all(np.diff(c) == 1)):
        return {"n": len(r), "counter0": int(c[0])}
    return {"n": len(r), "counter": True}


def encode_capture(channels: Sequence[Channel], readings: Sequence[Reading], header: dict[str, Any]) -> bytes:
    """One capture (already :func:`conform`-ed readings) as a run-log message (layout: module docstring)."""
    blocks = [_block(r) for r in readings]
    hb = json.dumps({**header, "blocks": blocks}, separators=(",", ":")).encode()
    parts = [_U32.pack(len(hb)), hb]
    for r, b in zip(readings, blocks):
        parts.append(r.t_s.astype("<f8", copy=False).tobytes())
        if b.get("counter"):
            parts.append(r.counter.astype("<i8", copy=False).tobytes())
        for c in channels:
            v = r.values[c.name]
            if c.ragged:
                parts.append(np.array([len(a) for a in v], dtype="<u4").tobytes())
                parts += [a.tobytes() for a in v]
            else:
                parts.append(v.tobytes())
    return b"".join(parts)


def decode_header(data: bytes) -> dict[str, Any]:
    """The JSON header of a readings message (cheap: the arrays are not read)."""
    (h,) = _U32.unpack_from(data)
    return json.loads(data[4:4 + h])


def decode_capture(data: bytes, channels: Sequence[Channel]) -> tuple[dict[str, Any], list[Reading]]:
    """``(header, readings)`` of a readings message of a sensor with ``channels``."""
    (h,) = _U32.unpack_from(data)
    head = json.loads(data[4:4 + h])
    pos = 4 + h
    readings = []

    def take(dtype: str, count: int) -> np.ndarray:
        nonlocal pos
        a = np.frombuffer(data, dtype=dtype, count=count, offset=pos)
        pos += a.nbytes
        return a

    for b in head["blocks"]:
        k = b["n"]
        t = take("<f8", k)
        counter = take("<i8", k) if b.get("counter") else None
        if "counter0" in b:
            counter = b["counter0"] + np.arange(k, dtype=np.int64)
        values: dict[str, Any] = {}
        for c in channels:
            per = int(np.prod(c.row_shape, dtype=np.int64))
            if c.ragged:
                counts = take("<u4", k)
                values[c.name] = [take(c.dtype, int(m) * per).reshape((int(m), *c.row_shape)) for m in counts]
            else:
                values[c.name] = take(c.dtype, k * per).reshape((k, *c.shape))
        readings.append(Reading(t, values, counter))
    return head, readings


def legacy_readings(blocks: Iterable[dict[str, Any]]) -> tuple[list[Channel], list[list[Reading]]]:
    """Readings of run logs written before generic readings: JSON blocks ``{t_s: [...], counter: [...], <name>:
    [[row, ...] per sample]}``, each other key a ragged float64 channel whose rows are padded with NaN to the
    widest row found in ``blocks`` (all the blocks of one sensor, so that its description is one)."""
    blocks = list(blocks)
    width: dict[str, int] = {}
    for b in blocks:
        for name, samples in b.items():
            if name not in ("t_s", "counter"):
                width[name] = max([width.get(name, 0)] + [len(row) for rows in samples for row in rows])
    channels = [Channel(name, "<f8", (None, w)) for name, w in width.items()]
    out = []
    for b in blocks:
        values = {}
        for c in channels:
            w = width[c.name]
            values[c.name] = [np.array([list(row) + [np.nan] * (w - len(row)) for row in rows], dtype=np.float64).reshape(-1, w)
                              for rows in b.get(c.name, [[] for _ in b["t_s"]])]
        out.append([Reading(np.array(b["t_s"], dtype=np.float64), values, np.array(b["counter"], dtype=np.int64))])
    return channels, out


def samples(readings: Sequence[Reading], channel: str) -> Any:
    """All samples of ``channel`` in ``readings`` (fixed: one array with the sample axis first; ragged: one list)."""
    parts = [r.values[channel] for r in readings if channel in r.values]
    if parts and isinstance(parts[0], list):
        return [a for p in parts for a in p]
    return np.concatenate(parts) if parts else np.empty((0,))


__all__ = ["Channel", "Reading", "conform", "encode_capture", "decode_capture", "decode_header", "legacy_readings",
           "samples", "schema_data", "channels_of_schema", "MESSAGE_ENCODING"]
