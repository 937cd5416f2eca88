"""Allan deviation of static records (``allantools.oadev``, overlapping, octave-spaced τ) and the IEEE Std
952 Annex C noise terms fitted to its slopes, each with its uncertainty.

- angle / velocity random walk N: the −½ slope, σ(τ) = N / √τ (N read at τ = 1 s);
- bias instability B: the flat part, B = min σ(τ) / √(2 ln 2 / π) (0.664);
- rate / acceleration random walk K: the +½ slope, σ(τ) = K √(τ / 3) (K read at τ = 3 s).

A slope is fitted (fixed slope, free level, in log–log) over the τ where the curve's local slope is within
:data:`SLOPE_BAND` of it (the first such run of τ for −½, the last for +½); a term whose slope the record
does not reach is reported as None.

Uncertainty: an Allan deviation at τ = m/f_s from M samples has the relative standard uncertainty
δ(τ) = 1 / √(2 (M/m − 1)) (the number of independent clusters M/m; IEEE Std 952-1997 Annex C; N. El-Sheimy,
H. Hou, X. Niu, "Analysis and modeling of inertial sensors using Allan variance", IEEE Trans. Instrum. Meas.
57(1), 140–149, 2008, section III). N and K are the 1/δ²-weighted mean level over their run of τ; their relative
uncertainty is the smallest δ of that run (the points of one run are nested clusters, not independent: combining
them would claim more than the data hold) or, where larger, the weighted spread of the run's levels about that
mean (the part of the run another noise term lifts); B's is the δ at the minimum.

B is sought over the τ with at least :data:`MIN_CLUSTERS` independent clusters (δ ≤ 25 %: the last octaves of a
record scatter too much to place a minimum) and is **resolved** only where the curve there shows a floor the white
noise cannot explain: its minimum σ_min at τ_min lies above the −½ line N/√τ_min by more than
:data:`RESOLVED_SIGMAS` times its δ. Then B = √(σ_min² − N²/τ_min) / 0.664 (the white part at τ_min removed: where
the curve has not flattened yet, σ_min alone would overstate B by up to √2), σ_B = B δ σ_min² / (σ_min² − N²/τ_min).
Otherwise B is not resolved (white noise only, or a record too short to leave the white noise): ``B`` is None and
``B_upper`` = σ_min / 0.664 the upper bound the record sets, with ``record_needed_s`` the record that would show a
floor at that level: the white line at half of it, τ* = (2N / σ_min)², with 51 clusters there (δ = 10 %):
T = 51 τ*.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .dataset import ImuDataset

SLOPE_BAND = 0.2  # local log–log slopes within ±0.2 of −½ or +½ count as that noise term's region
B_FACTOR = float(np.sqrt(2 * np.log(2) / np.pi))  # IEEE 952 C.3: σ at the flat part = 0.664 B
RESOLVED_SIGMAS = 3.0  # the minimum must stand this many δ above the white-noise line for B to be resolved
MIN_CLUSTERS = 9  # δ = 1/√(2·8) = 25 %: fewer clusters do not place a minimum
CLUSTERS_NEEDED = 51  # independent clusters at τ* for δ = 1/√(2·50) = 10 %
UNITS = {"acc": {"N": "m/s/√h", "B": "m/s^2", "K": "m/s^2/√h"}, "gyr": {"N": "deg/√h", "B": "deg/h", "K": "deg/h/√h"}}
_TO_UNITS = {"acc": {"N": 60.0, "B": 1.0, "K": 60.0},  # per √s → per √h: × 60
             "gyr": {"N": np.rad2deg(1) * 60.0, "B": np.rad2deg(1) * 3600.0, "K": np.rad2deg(1) * 3600.0 * 60.0}}
_SCALED = {"N": "N", "N_sigma": "N", "B": "B", "B_sigma": "B", "B_upper": "B", "K": "K", "K_sigma": "K"}


def allan_deviation(x: np.ndarray, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(τ s, overlapping Allan deviation) of a rate record ``x`` (SI) sampled at ``rate_hz``."""
    import allantools

    taus, ad, _, _ = allantools.oadev(np.asarray(x, float), rate=rate_hz, data_type="freq", taus="octave")
    return np.asarray(taus), np.asarray(ad)


def relative_uncertainty(taus: np.ndarray, samples: int, rate_hz: float) -> np.ndarray:
    """δ(τ) = 1/√(2 (M/m − 1)): the relative standard uncertainty of an Allan deviation from ``samples`` M at
    τ = m/f_s (El-Sheimy et al. 2008; infinite where fewer than two clusters fit)."""
    clusters = samples / (np.asarray(taus, float) * rate_hz)
    return np.where(clusters > 1.0, 1.0 / np.sqrt(2.0 * np.maximum(clusters - 1.0, 1e-300)), np.inf)


def noise_terms(taus: np.ndarray, ad: np.ndarray, samples: int, rate_hz: float) -> dict[str, Any]:
    """N, B, K (SI: per √s, SI, per s^1.5 · s) and their standard uncertainties from an Allan deviation curve of
    ``samples`` samples at ``rate_hz``; B's resolution (see the module)."""
    lt, la = np.log(taus), np.log(ad)
    slope = np.gradient(la, lt) if len(lt) > 2 else np.zeros_like(lt)
    delta = relative_uncertainty(taus, samples, rate_hz)

    def level(target: float, first: bool) -> tuple[float, float] | None:
        """The level of the ``target`` slope over its region and its relative uncertainty: the first run of τ
        within the band (−½: short τ) or the last (+½: long τ), so that a long τ whose scattered slope happens
        to pass −½ is not mixed in."""
        sel = np.abs(slope - target) <= SLOPE_BAND
        if not sel.any():
            return None
        idx = np.flatnonzero(sel)
        runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
        keep = runs[0] if first else runs[-1]
        keep = keep[np.isfinite(delta[keep])]
        if not len(keep):
            return None
        w = 1.0 / delta[keep] ** 2
        lv = la[keep] - target * lt[keep]
        mean = np.sum(w * lv) / np.sum(w)
        spread = np.sqrt(np.sum(w * (lv - mean) ** 2) / np.sum(w))  # the levels drift where another term adds
        return float(np.exp(mean)), float(max(delta[keep].min(), spread))

    n, k = level(-0.5, True), level(0.5, False)
    out: dict[str, Any] = {"N": None, "N_sigma": None, "K": None, "K_sigma": None}
    if n is not None:
        out["N"], out["N_sigma"] = n[0], n[0] * n[1]
    if k is not None:
        out["K"], out["K_sigma"] = k[0] * np.sqrt(3.0), k[0] * np.sqrt(3.0) * k[1]
    return {**out, **bias_instability(taus, ad, delta, out["N"], samples / rate_hz)}


def bias_instability(taus: np.ndarray, ad: np.ndarray, delta: np.ndarray, n_level: float | None,
                     record_s: float) -> dict[str, Any]:
    """B, its σ and whether the curve resolves it (the module's rule), else the upper bound and the record needed."""
    usable = np.flatnonzero(delta <= 1.0 / np.sqrt(2.0 * (MIN_CLUSTERS - 1)))
    i = int(usable[np.argmin(ad[usable])]) if len(usable) else int(np.argmin(ad))
    white2 = 0.0 if n_level is None else n_level**2 / taus[i]  # the white noise's Allan variance at τ_min
    if len(usable) >= 3 and ad[i] > np.sqrt(white2) * (1.0 + RESOLVED_SIGMAS * delta[i]):
        floor2 = ad[i] ** 2 - white2
        b = float(np.sqrt(floor2) / B_FACTOR)
        return {"B": b, "B_sigma": b * float(delta[i] * ad[i] ** 2 / floor2), "B_resolved": True, "B_upper": None,
                "record_needed_s": None, "B_note": f"minimum at τ = {taus[i]:.3g} s"}
    why = ("too short for an Allan minimum (fewer than three τ with 9 clusters)" if len(usable) < 3 else
           "the curve does not rise above the white noise's −½ line")
    needed = None if n_level is None else float(CLUSTERS_NEEDED * (2.0 * n_level / ad[i]) ** 2)
    note = f"not resolved: the record's {record_s:.3g} s are {why}" if len(usable) < 3 else \
        f"not resolved over the record's {record_s:.3g} s: {why}"
    note += "; B is at most the bound" + (f"; about {needed:.3g} s would show a floor at that level" if needed else "")
    return {"B": None, "B_sigma": None, "B_resolved": False, "B_upper": float(ad[i] / B_FACTOR), "record_needed_s": needed,
            "B_note": note}


def term_text(a: dict[str, Any], key: str, units: dict[str, str]) -> str:
    """One noise term of an axis (``N``, ``B``, ``K``) as text: value ± σ and unit, B's bound when not resolved, — when absent."""
    if key == "B" and not a.get("B_resolved") and a.get("B_upper") is not None:
        return f"< {a['B_upper']:.3g} {units['B']} (not resolved)"
    v, s = a.get(key), a.get(f"{key}_sigma")
    return "—" if v is None else f"{v:.3g} ± {s:.2g} {units[key]}"


def axis_line(name: str, a: dict[str, Any], units: dict[str, str]) -> str:
    """One axis of an Allan report in a line: N, B (or its bound), K, each ± its standard uncertainty."""
    return f"{name}: " + ", ".join(f"{k} {term_text(a, k, units)}" for k in ("N", "B", "K"))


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
                           "rate_hz": fs, "method": "allantools.oadev (overlapping), octave τ; IEEE 952 Annex C slopes; "
                           "σ from the number of independent clusters (El-Sheimy et al. 2008)",
                           "units": UNITS, "axes": {}}
    for c, name in enumerate(("acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z")):
        taus, ad = allan_deviation(y[:, c], fs)
        terms = noise_terms(taus, ad, int(rows.sum()), fs)
        triad = name[:3]
        conv = {k: (None if terms[k] is None else terms[k] * _TO_UNITS[triad][u]) for k, u in _SCALED.items()}
        out["axes"][name] = {"tau_s": taus.tolist(), "adev": ad.tolist(), **terms, **conv, "si": terms}
    return out
