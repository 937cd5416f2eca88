"""The star-sensor telemetry frame (docs/hardware.md): sync word, counter, timestamp, centroids, CRC-16.

    offset  size  field
    0       2     sync word 0xEB 0x90
    2       1     version (1)
    3       1     star count n
    4       4     frame counter, uint32 little-endian (wraps)
    8       8     timestamp, uint64 little-endian, microseconds of the sensor clock
    16      21·n  per star: fov id uint8, u float64, v float64 (px), flux float32 (little-endian)
    16+21n  2     CRC-16/CCITT-FALSE over bytes 0 .. 15+21n, big-endian

Counter request (driver to sensor, on a byte stream): ``0xEB 0x91`` + uint32 little-endian N: the next
frame is numbered N (what a capture asks for, so that the numbering of its frames does not depend on
when it began).
"""
from __future__ import annotations

import struct

from metrostand.plugins.multifov.spots import Spot, StarFrame
from metrostand.transport.framing import FrameReader, numbers_after, seal

SYNC = b"\xeb\x90"
VERSION = 1
_HEAD = struct.Struct("<BBIQ")
_STAR = struct.Struct("<Bddf")


SET_COUNTER = b"\xeb\x91"
_COUNTER = struct.Struct("<I")


def set_counter(n: int) -> bytes:
    return SET_COUNTER + _COUNTER.pack(n & 0xFFFFFFFF)


def counter_requests(data: bytes) -> list[int]:
    """The counters asked for in ``data`` (whole requests; the emulator reads them as they come)."""
    return numbers_after(data, SET_COUNTER)


def encode(counter: int, t_s: float, spots: list[Spot]) -> bytes:
    body = _HEAD.pack(VERSION, len(spots), counter & 0xFFFFFFFF, round(t_s * 1e6))
    body += b"".join(_STAR.pack(s.fov, s.u_px, s.v_px, s.flux or 0.0) for s in spots)
    return seal(SYNC, body)


def body_length(after_sync: bytes) -> int | None:
    if len(after_sync) < 2:
        return None
    if after_sync[0] != VERSION:
        return -1
    return _HEAD.size + _STAR.size * after_sync[1]


def decode(body: bytes) -> StarFrame:
    _, n, counter, t_us = _HEAD.unpack_from(body)
    spots = [Spot(fov, u, v, flux=flux) for fov, u, v, flux in (_STAR.unpack_from(body, _HEAD.size + k * _STAR.size) for k in range(n))]
    return StarFrame(t_us * 1e-6, counter, spots)


def reader() -> FrameReader:
    return FrameReader(SYNC, body_length, max_body=_HEAD.size + 255 * _STAR.size)
