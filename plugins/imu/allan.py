"""Allan deviation of static records (``allantools.oadev``, overlapping, octave-spaced τ) and the IEEE Std
952 Annex C noise terms fitted to its slopes.

- angle / velocity random walk N: the −½ slope, σ(τ) = N / √τ (N read at τ = 1 s);
- bias instability B: the flat part, B = min σ(τ) / √(2 ln 2 / π) (0.664);
- rate / acceleration random walk K: the +½ slope, σ(τ) = K √(τ / 3) (K read at τ = 3 s).

A slope is fitted (fixed slope, free level, in log–log) over the τ where the curve's local slope is within
:data:`SLOPE_BAND` of it (the first such run of τ for −½, the last for +½); a term whose slope the record
does not reach is reported as None.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .dataset import ImuDataset

SLOPE_BAND = 0.2  # local log–log slopes within ±0.2 of −½ or +½ count as that noise term's region
B_FACTOR = float(np.sqrt(2 * np.log(2) / np.pi))  # IEEE 952 C.3: σ at the flat part = 0.664 B
UNITS = {"acc": {"N": "m/s/√h", "B": "m/s^2", "K": "m/s^2/√h"}, "gyr": {"N": "deg/√h", "B": "deg/h", "K": "deg/h/√h"}}
_TO_UNITS = {"acc": {"N": 60.0, "B": 1.0, "K": 60.0},  # per √s → per √h: × 60
             "gyr": {"N": np.rad2deg(1) * 60.0, "B": np.rad2deg(1) * 3600.0, "K": np.rad2deg(1) * 3600.0 * 60.0}}


def allan_deviation(x: np.ndarray, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(τ s, overlapping Allan deviation) of a rate record ``x`` (SI) sampled at ``rate_hz``."""
    import allantools

    taus, ad, _, _ = allantools.oadev(np.asarray(x, float), rate=rate_hz, data_type="freq", taus="octave")
    return np.asarray(taus), np.asarray(ad)


def noise_terms(taus: np.ndarray, ad: np.ndarray) -> dict[str, float | None]:
    """N, B, K (SI: per √s, SI, per s^1.5 · s) from an Allan deviation curve."""
    lt, la = np.log(taus), np.log(ad)
    slope = np.gradient(la, lt) if len(lt) > 2 else np.zeros_like(lt)

    def level(target: float, first: bool) -> float | None:
        """The level of the ``target`` slope over its region: the first run of τ within the band (−½: short τ)
        or the last (+½: long τ), so that a long τ whose scattered slope happens to pass −½ is not mixed in."""
        sel = np.abs(slope - target) <= SLOPE_BAND
        if not sel.any():
            return None
        idx = np.flatnonzero(sel)
        runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
        keep = runs[0] if first else runs[-1]
        return float(np.exp(np.mean(la[keep] - target * lt[keep])))

    n_level, k_level = level(-0.5, True), level(0.5, False)
    interior = slope[1:-1] if len(slope) > 2 else slope
    flat = bool(np.any(np.abs(interior) <= SLOPE_BAND)) or bool(np.any(np.diff(np.sign(slope)) > 0))
    return {"N": n_level, "B": float(ad.min() / B_FACTOR) if flat else None,
            "K": None if k_level is None else k_level * np.sqrt(3.0)}


def allan_report(ds: ImuDataset, segment: str | None = None, p: np.ndarray | None = None) -> dict[str, Any]:
    """Allan deviation and noise terms of each output of the longest static segment (or ``segment``), raw
    outputs or calibrated with the base vector ``p`` (SI)."""
    from .calibrate import calibrated

    static = ds.kind == "static"
    if not static.any():
        raise ValueError(f"{ds.path or ds.name}: no static segment for an Allan deviation")
    labels, counts = np.unique(ds.segment[static], return_counts=True)
    label = segment or str(labels[np.argmax(counts)])
    if label not in labels:
        raise ValueError(f"{ds.path or ds.name}: --segment {label}: no static segment of that name "
                         f"(static: {', '.join(map(str, labels))})")
    rows = ds.segment == label
    y = calibrated(ds, p)[rows] if p is not None else ds.y[rows] / ds.nominal_scales.ravel()
    fs = ds.sample_rate_hz
    out: dict[str, Any] = {"segment": label, "samples": int(rows.sum()), "duration_s": float(rows.sum() / fs),
                           "rate_hz": fs, "method": "allantools.oadev (overlapping), octave τ; IEEE 952 Annex C slopes",
                           "units": UNITS, "axes": {}}
    for c, name in enumerate(("acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z")):
        taus, ad = allan_deviation(y[:, c], fs)
        terms = noise_terms(taus, ad)
        triad = name[:3]
        out["axes"][name] = {"tau_s": taus.tolist(), "adev": ad.tolist(),
                             **{k: (None if v is None else v * _TO_UNITS[triad][k]) for k, v in terms.items()},
                             "si": terms}
    return out
