"""IMU data from a run: an ``imu-dataset/1`` data set from point records, or from a run log.

A point with the ``rate`` step's tag ``rates_deg_s`` is a ``rate`` segment, any other a ``static`` one;
each point is its own segment (label ``s<seq>`` / ``r<seq>``). Sample times are the readings' ``t_s`` (stand
clock, s). Table angles: a static point's reported angles; during a rate point the reported angles at its
capture's start plus the commanded rates times the time since its first sample (one capture per rate point:
the ``rate`` step's ``capture``), or, when the readings carry a ``table_deg`` channel (an IMU stream whose
frames hold the encoder angles latched at each sample, ``imu/serial_imu``), those angles. Roles: every sample of a ``test`` point, and the last ``test_fraction`` of
each segment's samples, are ``test``. Outputs are in the units of the sensor's ``describe()`` (a run log
records them); the site, the table's axes, the nominal mounting and the noise (optional) come from the
stand's ``nominal.imu`` section (:data:`NOMINAL_SCHEMA`); a simulated IMU's hidden truth goes to ``truth``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .device import AXES_SCHEMA, CHANNELS, SITE_SCHEMA, VEC3_SCHEMA
from metrostand.errors import UserError
from metrostand.readings import channels_of_schema

AXES = ("outer", "middle", "inner")
NOMINAL_SCHEMA = {"type": "object", "additionalProperties": False, "properties": {
    "sensor": {"type": "string", "description": "the IMU device (default: the stand's first device of kind imu)"},
    "site": SITE_SCHEMA, "turntable": {"type": "object", "additionalProperties": False, "properties": {"axes": AXES_SCHEMA}},
    "mount_deg": VEC3_SCHEMA,
    "noise": {"type": "object", "additionalProperties": False, "properties": {
        "sigma_acc": {"type": "number", "exclusiveMinimum": 0}, "sigma_gyr": {"type": "number", "exclusiveMinimum": 0}}}}}
SI_UNITS = {c.name: c.unit for c in CHANNELS}
TEST_FRACTION = 0.2


def imu_device(stand: dict[str, Any], nominal: dict[str, Any] | None) -> str | None:
    """The IMU's device name: ``nominal.imu.sensor``, else the stand's first device of kind ``imu``."""
    if nominal and nominal.get("sensor"):
        return str(nominal["sensor"])
    return next((n for n, d in (stand.get("devices") or {}).items() if isinstance(d, dict) and d.get("kind") == "imu"), None)


def _truth(stand: dict[str, Any], device: str | None) -> dict[str, Any] | None:
    """A simulated IMU's hidden truth (every base parameter, the effects), from its stand settings."""
    dev = (stand.get("devices") or {}).get(device or "", {})
    if dev.get("plugin") != "sim_imu":
        return None
    from .source import source_from_settings

    src = source_from_settings(dev.get("settings") or {})
    return {"parameters": src.base_truth(), "effects": [dict(e) for e in src.effects]}


def dataset_from_points(points: Sequence[Any], stand: dict[str, Any], nominal: dict[str, Any] | None, name: str, *,
                        units: dict[str, str] | None = None, test_fraction: float = TEST_FRACTION, serial: str = "") -> Any:
    """An :class:`.dataset.ImuDataset` of the IMU samples of ``points`` (module docstring); ``serial``: the unit
    under test's (imu.md §5 ``sensor.serial``); ValueError when none."""
    from .dataset import ImuDataset
    from .simulate import SITE, split_roles

    nominal = nominal or {}
    device = imu_device(stand, nominal)
    t, seg, kind, ang, rat, y, test = [], [], [], [], [], [], []
    for p in points:
        rs = [r for r in p.readings if "acc" in r.values and "gyr" in r.values and (device is None or r.device in ("", device))]
        if not rs:
            continue
        tt = np.concatenate([r.t_s for r in rs])
        n = len(tt)
        base = np.array([float(p.angles_deg.get(a, 0.0)) for a in AXES])
        rates = np.array([float((p.tags.get("rates_deg_s") or {}).get(a, 0.0)) for a in AXES])
        moving = "rates_deg_s" in p.tags
        t.append(tt)
        seg += [f"{'r' if moving else 's'}{p.seq:03d}"] * n
        kind += ["rate" if moving else "static"] * n
        latched = [r.values.get("table_deg") for r in rs]
        if all(a is not None for a in latched) and not np.isnan(np.concatenate(latched)).any():
            ang.append(np.concatenate(latched))  # encoder angles latched at the samples (an IMU stream's, docs/hardware.md)
        else:
            ang.append(base + np.outer(tt - tt[0], rates))
        rat.append(np.tile(rates, (n, 1)))
        y.append(np.concatenate([np.concatenate([r.values["acc"] for r in rs]), np.concatenate([r.values["gyr"] for r in rs])], 1))
        test += [p.role == "test"] * n
    if not t:
        raise ValueError(f"no IMU samples (channels acc and gyr{' of ' + device if device else ''}) in the run's points")
    ts = np.concatenate(t)
    segment = np.array(seg)
    role = split_roles(segment, test_fraction)
    role[np.array(test)] = "test"
    fs = float(1.0 / np.median(np.diff(ts))) if len(ts) > 1 else 1.0
    units = {**SI_UNITS, **(units or {})}
    sensor = {"name": device or "imu", "serial": serial, "sample_rate_hz": round(fs, 9), "units": {"acc": units["acc"], "gyr": units["gyr"]},
              "mount_deg": list(nominal.get("mount_deg") or [0.0, 0.0, 0.0])}
    axes = (nominal.get("turntable") or {}).get("axes")
    ax = np.eye(3) if axes is None else np.array([axes[a] for a in AXES], float)
    yy = np.concatenate(y)
    if units["gyr"] == "deg/s":
        yy[:, 3:] = np.deg2rad(yy[:, 3:])
    return ImuDataset(name, sensor, {**SITE, **(nominal.get("site") or {})}, ax, ts, segment, np.array(kind),
                      np.concatenate(ang), np.concatenate(rat), yy, role, nominal.get("noise"), _truth(stand, device))


def dataset_from_runlog(path: str | Path, warn: Callable[[str], None] | None = None, reader: Any = None) -> Any:
    """The IMU data set of a run log (a UserError for a log that is not a run log or holds no IMU sample; a
    partial log is used as it is, after ``warn`` got one line saying so); ``reader``: the log's
    :class:`~metrostand.runlog.RunLogReader` when the caller read it already (else it is read here)."""
    import yaml

    from metrostand.runlog import RunLogReader

    reader = RunLogReader(path) if reader is None else reader
    reader.require_run()
    partial = reader.partial()
    points = reader.points()
    if partial is not None and warn is not None:
        warn(str(UserError(f"{partial.what}; using the {len(points)} points found", file=path, hint=partial.hint)))
    stand = yaml.safe_load(reader.attachments["stand"]) or {}
    nominal = (stand.get("nominal") or {}).get("imu")
    device = imu_device(stand, nominal)
    info = reader.channels.get(f"/sensor/{device}/readings")
    units = {c.name: c.unit for c in channels_of_schema(info.schema_data)} if info and info.schema_data else None
    try:
        ds = dataset_from_points(points, stand, nominal, Path(path).stem, units=units,
                                 serial=(reader.run_info().get("unit_under_test") or {}).get("serial") or "")
    except ValueError as exc:
        raise UserError(str(exc), file=path, hint="give the run log of an IMU procedure (procedures/imu_*.yaml)") from None
    ds.path = Path(path)
    return ds


def imu_data(path: str | Path, warn: Callable[[str], None] | None = None, reader: Any = None) -> tuple[Any, list[str]]:
    """The IMU data at ``path`` (an ``imu-dataset/1`` descriptor, or a run log's IMU samples; ``reader`` as in
    :func:`dataset_from_runlog`) and the base parameters it cannot determine (run logs: :func:`held`; a data set
    names what it holds itself)."""
    if str(path).lower().endswith(".mcap"):
        ds = dataset_from_runlog(path, warn=warn, reader=reader)
        return ds, held(ds)
    from .dataset import read_dataset

    return read_dataset(path), []


def held(ds: Any) -> list[str]:
    """Base parameters a run's data cannot determine, held at their nominal values: without rate segments the
    gyro scales and misalignments (static positions show the gyro its biases only)."""
    from .model import MISALIGNMENT

    if np.any(ds.kind != "static"):
        return []
    return [f"gyr.s_{a}" for a in "xyz"] + [f"gyr.{n}" for n in MISALIGNMENT]


# -- the analyses a procedure ends with --------------------------------------------------------------
def _dataset(points: list[Any], ctx: Any) -> Any:
    ds = dataset_from_points(points, ctx.stand, ctx.nominal, str(ctx.stand.get("name") or "imu"),
                             test_fraction=float(ctx.args.get("test_fraction", TEST_FRACTION)), serial=ctx.unit.get("serial") or "")
    if ctx.args.get("dataset"):
        from .dataset import write_dataset

        write_dataset(ds, Path(ctx.out_dir) / ctx.args["dataset"])
    return ds


def calibration_analysis(points: list[Any], ctx: Any) -> dict[str, Any]:
    """``imu_calibration``: the base fit (plus ``args.effects`` ids) of the run's IMU samples; ``args.dataset``:
    also write the data set there (relative to the run's result folder)."""
    from .calibrate import fit_dataset, to_json
    from .effects import EFFECTS

    ds = _dataset(points, ctx)
    effects = [EFFECTS[e]() for e in ctx.args.get("effects", [])]
    res = fit_dataset(ds, effects, fixed=list(ctx.args.get("fixed") or held(ds)))
    return to_json(ds, res, effects)


def diagnosis_analysis(points: list[Any], ctx: Any) -> dict[str, Any]:
    """``imu_diagnosis``: the diagnosis of the run's IMU samples (what the base model misses)."""
    from .diagnose import ImuProblem, diagnose

    ds = _dataset(points, ctx)
    return diagnose(ImuProblem(ds, fixed=list(ctx.args.get("fixed") or held(ds))), alpha=float(ctx.args.get("alpha", 0.01)))


def allan_analysis(points: list[Any], ctx: Any) -> dict[str, Any]:
    """``imu_allan``: the Allan deviation of the run's longest static record (IEEE 952 terms, :mod:`.allan`)."""
    from .allan import allan_report

    return allan_report(_dataset(points, ctx), ctx.args.get("segment"), None)


def summarize(doc: dict[str, Any]) -> list[str]:
    if "axes" in doc and "units" in doc:  # an Allan report
        from .allan import axis_line

        return [axis_line(name, a, doc["units"][name[:3]]) for name, a in doc["axes"].items()]
    if doc.get("format") == "imu-calibration/1":
        m = doc["metrics"]
        static = sum(s["samples"] for s in m["segments"] if s["kind"] == "static" and s["role"] == "cal")
        return [f"χ²/dof acc {m['chi2_dof']['acc']:.3f}, gyr {m['chi2_dof']['gyr']:.3f}; static specific force rms "
                f"{m['static_specific_force_rms_mps2']['cal']:.3g} m/s² over {static} static samples"]
    from .diagnose import summary_line

    return [summary_line(doc)]
