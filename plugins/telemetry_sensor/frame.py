"""The star-sensor telemetry frame (docs/hardware.md): sync word, counter, timestamp, centroids, CRC-16.

    offset  size  field
    0       2     sync word 0xEB 0x90
    2       1     version (1)
    3       1     star count n
    4       4     frame counter, uint32 little-endian (wraps)
    8       8     timestamp, uint64 little-endian, microseconds of the sensor clock
    16      21·n  per star: fov id uint8, u float64, v float64 (px), flux float32 (little-endian)
    16+21n  2     CRC-16/CCITT-FALSE over bytes 0 .. 15+21n, big-endian
"""
from __future__ import annotations

import struct

from metrostand.plugins.multifov.spots import Spot, StarFrame
from metrostand.transport.framing import FrameReader, seal

SYNC = b"\xeb\x90"
VERSION = 1
_HEAD = struct.Struct("<BBIQ")
_STAR = struct.Struct("<Bddf")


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
