"""Simulated IMU data sets on a three-axis turntable: procedures' designs, the one model, the noise.

Designs (:data:`DESIGNS`): ``positions24`` (the 24 orientations of a cube with faces along the table's
axes, static), ``faces6`` (one heading per face), each optionally with ``rates`` (± rates about each IMU
axis: the outer axis turns the IMU about P x, the middle about P y, the inner about P z) and
``single`` (one level position: the long static record of an Allan test). The table jumps between
segments (transitions are not simulated: the fit does not use them).

Noise per sample (imu.md section 3): white σ, plus optionally bias instability (a first-order
Gauss–Markov bias of the given σ and correlation time) and rate/acceleration random walk K (per √s).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from metrostand.plugins.multifov import rotations as rz

from .names import DESIGNS

from .dataset import ImuDataset
from .effects import EFFECTS
from .model import BASE_NAMES, ImuModel

SITE = {"g_mps2": 9.80665, "latitude_deg": 48.0, "up_T": [0.0, 0.0, 1.0], "north_T": [1.0, 0.0, 0.0]}
RATES_DPS = (1.0, 10.0, 100.0, 300.0)


def cube_positions(count: int) -> list[tuple[float, float, float]]:
    """(outer, middle, inner) deg of ``count`` distinct orientations of P (24: all of the cube's, 6: one per
    face up), in a fixed order; axes x, y, z."""
    seen: dict[tuple, tuple[float, float, float]] = {}
    for a, b, c in itertools.product((0.0, 90.0, 180.0, 270.0), repeat=3):
        R = rz.rot(np.eye(3)[0], np.deg2rad(a)) @ rz.rot(np.eye(3)[1], np.deg2rad(b)) @ rz.rot(np.eye(3)[2], np.deg2rad(c))
        seen.setdefault(tuple(np.round(R).astype(int).ravel()), (a, b, c))
    positions = list(seen.values())
    if count == 24:
        return positions
    faces: dict[tuple, tuple[float, float, float]] = {}
    for pos in positions:
        R = rz.rot(np.eye(3)[0], np.deg2rad(pos[0])) @ rz.rot(np.eye(3)[1], np.deg2rad(pos[1])) @ rz.rot(np.eye(3)[2], np.deg2rad(pos[2]))
        faces.setdefault(tuple(np.round(R.T @ [0, 0, 1]).astype(int)), pos)
    return list(faces.values())[:count]


@dataclass
class Design:
    """A procedure's segments: static positions (deg) and rate segments (axis index, deg/s)."""

    positions: list[tuple[float, float, float]]
    rates: list[tuple[int, float]] = field(default_factory=list)
    static_s: float = 10.0
    rate_s: float = 5.0
    test_fraction: float = 0.2  # the last part of each segment: test samples


def design(name: str, *, static_s: float = 10.0, rate_s: float = 5.0, rates: Sequence[float] = RATES_DPS) -> Design:
    """``positions24``, ``faces6``, either + ``_rates``; ``single`` (one level position): one of :data:`DESIGNS`."""
    if name not in DESIGNS:
        raise ValueError(f"unknown design {name!r} (known: {', '.join(DESIGNS)})")
    base, _, extra = name.partition("_")
    positions = {"positions24": cube_positions(24), "faces6": cube_positions(6), "single": [(0.0, 0.0, 0.0)]}[base]
    rate_list = [(axis, s * r) for axis in range(3) for r in rates for s in (1, -1)] if extra == "rates" else []
    return Design(positions, rate_list, static_s, rate_s)


def noise_state() -> dict[str, list[list[float]]]:
    """A fresh ``state`` for :meth:`Noise.series` of the two triads (acc, gyr): no bias instability nor random walk yet."""
    return {"gm": [[0.0] * 3, [0.0] * 3], "rw": [[0.0] * 3, [0.0] * 3]}


@dataclass
class Noise:
    """Per-sample noise of one triad (SI): white σ, bias instability (σ, correlation time s), random walk K /√s."""

    white: float
    instability: float = 0.0
    tau_s: float = 100.0
    random_walk: float = 0.0

    def series(self, n: int, fs: float, rng: np.random.Generator, state: dict[str, Any] | None = None,
               triad: int = 0) -> np.ndarray:
        """(n, 3) noise at sample rate ``fs``. With ``state`` (``{"gm": [...], "rw": [...]}``, per triad the
        last bias-instability and random-walk values) the series continues from it and updates it."""
        out = rng.normal(0.0, self.white, (n, 3))
        dt = 1.0 / fs
        if self.instability:
            from scipy.signal import lfilter

            a = np.exp(-dt / self.tau_s)
            drive = rng.normal(0.0, self.instability * np.sqrt(1 - a * a), (n, 3))
            last = np.zeros(3) if state is None else np.asarray(state["gm"][triad], float)
            gm, _ = lfilter([1.0], [1.0, -a], drive, axis=0, zi=(a * last)[None, :])
            out += gm
            if state is not None and n:
                state["gm"][triad] = gm[-1].tolist()
        if self.random_walk:
            last = np.zeros(3) if state is None else np.asarray(state["rw"][triad], float)
            rw = last + np.cumsum(rng.normal(0.0, self.random_walk * np.sqrt(dt), (n, 3)), axis=0)
            out += rw
            if state is not None and n:
                state["rw"][triad] = rw[-1].tolist()
        return out


def true_parameters(rng: np.random.Generator, scales: np.ndarray | None = None) -> dict[str, float]:
    """A random realistic base truth: scales 1 ± 1 %, misalignments ± 2 mrad, biases ± 0.1 m/s², ± 5 mrad/s."""
    out: dict[str, float] = {}
    for t, triad in enumerate(("acc", "gyr")):
        for a, axis in enumerate("xyz"):
            out[f"{triad}.s_{axis}"] = float((1.0 if scales is None else scales[t, a]) * (1 + rng.uniform(-0.01, 0.01)))
            out[f"{triad}.b_{axis}"] = float(rng.uniform(-1, 1) * (0.1 if triad == "acc" else 5e-3)
                                             * (1.0 if scales is None else scales[t, a]))
        for n in ("n_xy", "n_xz", "n_yx", "n_yz", "n_zx", "n_zy"):
            out[f"{triad}.{n}"] = float(rng.uniform(-2e-3, 2e-3))
    return out


def simulate(des: Design, truth: dict[str, float], *, fs: float = 200.0, noise: tuple[Noise, Noise] | None = None,
             effects: Sequence[dict[str, Any]] = (), seed: int = 0, name: str = "sim",
             site: dict[str, Any] | None = None) -> ImuDataset:
    """Samples of a design through the model with ``truth`` (base names), hidden ``effects``
    (``{"id": ..., name: value}``; missing values are 0) and noise (white defaults 0.005 m/s², 2e-4 rad/s)."""
    rng = np.random.default_rng(seed)
    site = dict(site or SITE)
    noise = noise or (Noise(0.005), Noise(2e-4))
    t_parts, seg, kind, ang, rat = [], [], [], [], []
    t0 = 0.0
    for k, pos in enumerate(des.positions):
        n = int(round(des.static_s * fs))
        t_parts.append(t0 + np.arange(n) / fs)
        seg += [f"p{k:02d}"] * n
        kind += ["static"] * n
        ang.append(np.tile(pos, (n, 1)))
        rat.append(np.zeros((n, 3)))
        t0 += des.static_s + 1.0
    for k, (axis, r) in enumerate(des.rates):
        n = int(round(des.rate_s * fs))
        tt = np.arange(n) / fs
        t_parts.append(t0 + tt)
        seg += [f"r{k:02d}"] * n
        kind += ["rate"] * n
        a = np.zeros((n, 3))
        a[:, axis] = r * tt
        ang.append(a)
        rr = np.zeros((n, 3))
        rr[:, axis] = r
        rat.append(rr)
        t0 += des.rate_s + 1.0
    t = np.concatenate(t_parts)
    segment, kinds = np.array(seg), np.array(kind)
    role = split_roles(segment, des.test_fraction)
    sensor = {"name": name, "serial": "SIM-0001", "sample_rate_hz": fs, "units": {"acc": "m/s^2", "gyr": "rad/s"},
              "mount_deg": [0.0, 0.0, 0.0]}
    ds = ImuDataset(name, sensor, site, np.eye(3), t, segment, kinds, np.concatenate(ang), np.concatenate(rat),
                    np.zeros((len(t), 6)), role, {"sigma_acc": noise[0].white, "sigma_gyr": noise[1].white},
                    {"parameters": dict(truth), "effects": [dict(e) for e in effects]})
    rows = ds.sample_rows()
    model_effects = [e for e in effects if e["id"] != "outliers"]
    effs = [EFFECTS[e["id"]]() for e in model_effects]
    p = [truth[k] for k in BASE_NAMES]
    for eff, spec in zip(effs, model_effects):
        p += [float(spec.get(n, 0.0)) for n in eff.names(rows)]
    ds.y = ImuModel(effs).predict(np.asarray(p), rows)[0]
    ds.y += np.concatenate([noise[0].series(len(t), fs, rng), noise[1].series(len(t), fs, rng)], axis=1)
    for spec in effects:
        if spec["id"] == "outliers":
            ds.truth["outlier_samples"] = _spikes(ds, spec, noise, rng).tolist()
    return ds


def _spikes(ds: ImuDataset, spec: dict[str, Any], noise: tuple[Noise, Noise], rng: np.random.Generator) -> np.ndarray:
    """The ``outliers`` mode: ``count`` samples (cal, not test) get one output off by ± ``size_sigma`` white σ."""
    cal = np.flatnonzero(ds.role == "cal")
    idx = np.sort(rng.choice(cal, int(spec.get("count", 5)), replace=False))
    col = rng.integers(0, 6, len(idx))
    sigma = np.array([noise[c // 3].white for c in col])
    ds.y[idx, col] += rng.choice([-1.0, 1.0], len(idx)) * float(spec.get("size_sigma", 30.0)) * sigma
    return idx


def split_roles(segment: np.ndarray, test_fraction: float) -> np.ndarray:
    """Per sample "cal" or "test": the last ``test_fraction`` of every run of equal ``segment`` labels is held out."""
    role = np.full(len(segment), "cal", dtype=object)
    if test_fraction > 0:
        starts = np.flatnonzero(np.r_[True, segment[1:] != segment[:-1]])
        for a, b in zip(starts, np.r_[starts[1:], len(segment)]):
            role[b - int(round((b - a) * test_fraction)): b] = "test"
    return role.astype(str)
