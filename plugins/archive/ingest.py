"""Registering files in the archive: run logs (``.mcap``), calibration documents (JSON) and certificates (PDF, HTML).

A run log gives its sensor (the stand's device in the ``sensor`` role, with the identity the device
reported at the start, ``devices`` metadata), stand, procedure, operator, times, status and point count,
and registers the calibration results its analyses wrote (``/analysis/<name>``). A calibration file or a
certificate belongs to the run whose results folder holds it (``runs/a/calibration.json`` → ``runs/a.mcap``,
registered with it), else to the run named by ``--run``, else (certificates) to the registered run whose
SHA-256 it quotes (:data:`QUOTED_RUN`, which the certificate writer puts into a PDF's document information and an
HTML's ``<meta name="keywords">``); a calibration without a run needs ``--serial``. One ``add`` of several files
registers the run logs first (:func:`registration_order`). Registering a file again changes nothing;
a run log that changed since it was registered is refused (``archive verify`` reports it). A run is its SHA-256:
a log with a registered run's SHA-256 under another path is a copy of that run (:class:`.models.RunCopy`), and what
belongs to the copy (its results folder) belongs to the run.
"""
from __future__ import annotations

import json
import re
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from metrostand.errors import UserError, read_text
from metrostand.runlog import RunLogReader, sha256_of
from metrostand.validation import best_schema_error, load_schema, schema_format

from .models import Calibration, Certificate, Result, Run, RunCopy, Sensor, Verdict
from .results import SENSOR_TYPES, doc_hash, quantities

MEDIA_TYPES = {".pdf": "application/pdf", ".html": "text/html", ".htm": "text/html"}
QUOTED_RUN = re.compile(rb"metrostand-run-sha256:([0-9a-f]{64})")  # the run log a certificate names (docs/archive.md)
BUDGET_FORMAT = schema_format("metrostand-budget-1.schema.json")  # the uncertainty plugin's FORMAT, from their schema


def now() -> datetime:
    return datetime.now(timezone.utc)


def registration_order(paths: list[str]) -> list[str]:
    """``paths`` with the run logs first, then calibrations and budgets, then certificates (each keeps its order):
    what a certificate or calibration belongs to is registered before it."""
    def rank(p: str) -> int:
        suffix = Path(p).suffix.lower()
        return 0 if suffix == ".mcap" else 2 if suffix in MEDIA_TYPES else 1

    return sorted(paths, key=rank)


def add_file(session: Any, path: str | Path, *, serial: str | None = None, sensor_type: str | None = None,
             run: str | None = None, operator: str | None = None) -> list[str]:
    """Register ``path`` (kind told by its content and suffix); returns one line per thing registered."""
    path = Path(path)
    if not path.is_file():
        raise UserError("no such file" if not path.exists() else "is a folder, not a file", file=path,
                        hint="give a run log (.mcap), a calibration (.json) or a certificate (.pdf, .html)")
    with open(path, "rb") as f:
        head = f.read(8)
    if head.startswith(b"\x89MCAP") or path.suffix.lower() == ".mcap":
        return register_run(session, path, serial=serial, operator=operator)[1]
    if path.suffix.lower() in MEDIA_TYPES:
        return [register_certificate(session, path, run=run)]
    if path.suffix.lower() == ".json":
        return register_calibration_file(session, path, serial=serial, sensor_type=sensor_type, run=run)
    raise UserError("neither a run log, a calibration document nor a certificate", file=path,
                    hint="give a run log (.mcap), a calibration (.json: multifov-calibration/1, imu-calibration/1) or a "
                         "certificate (.pdf, .html)")


# -- run logs ----------------------------------------------------------------------------------

def register_run(session: Any, path: Path, *, serial: str | None = None, operator: str | None = None,
                 status: str | None = None, update: bool = False) -> tuple[Run, list[str]]:
    """Register (or, with ``update``, bring up to date) the run log ``path`` and the calibrations it holds."""
    key = str(path.resolve())
    run = session.query(Run).filter_by(log_path=key).one_or_none()
    digest = sha256_of(path) if path.is_file() else ""  # not a file: the reader says what it is
    if run is not None and digest and not update and run.status != "running":  # a changed log says so, damaged or not
        _unchanged(path, digest, run.sha256, f"run #{run.id}")
        _same_unit(path, run, serial)
        return run, [f"{path}: already registered as run #{run.id}"]
    if run is None and digest:  # a copy of a registered run, changed or not, says so before its log is parsed
        copy = _copy_of(session, path, digest, serial)
        if copy is not None:
            return copy
    reader = RunLogReader(path)
    info = reader.require_run()
    item = item_of(reader, serial)
    sensor = sensor_row(session, *item) if item else None
    started = _utc_ns(info.get("epoch_ns"))
    ends = [e for e in reader.iter_topic("/procedure/events") if e.get("event") == "teardown"]
    run = run or Run(log_path=key, registered_at=now())
    session.add(run)
    run.sensor, run.sha256, run.size_bytes = sensor, digest, path.stat().st_size
    run.stand, run.procedure = info.get("stand_name"), info.get("procedure_name")
    run.operator = info.get("operator") or operator or run.operator
    run.started_at, run.points = started, reader.point_count()
    run.ended_at = _utc_ns(reader.messages[-1][1]) if ends and reader.messages else None
    run.status = status or (ends[-1].get("status", "ended") if ends else "interrupted" if reader.truncated else "running")
    verdict = reader.verdict()
    if verdict is not None:
        run.verdicts = [Verdict(name="run", outcome=verdict.get("outcome", "?"), detail=json.dumps(
            {k: verdict.get(k) for k in ("procedure", "ended", "unit_under_test")}, default=str))]
        run.verdicts += [Verdict(name=m.get("name", "?"), outcome=m.get("outcome", "?"), detail=json.dumps(m, default=str))
                         for m in verdict.get("measurements", [])]
    session.flush()
    lines = [f"{path}: run #{run.id} ({run.status}, {run.points} points, stand {run.stand}, "
             f"sensor {sensor.type} {sensor.serial})" if sensor else f"{path}: run #{run.id} ({run.status}, no sensor)"]
    for topic, doc in _analysis_documents(reader):
        lines.append(register_calibration(session, doc, f"{key}#{topic}", run=run, sensor=sensor)[1])
    return run, lines


def _unchanged(path: Path, digest: str, registered: str | None, what: str) -> None:
    if registered != digest:
        raise UserError(f"changed since it was registered as {what} (SHA-256 {(registered or '?')[:12]}…, now {digest[:12]}…)",
                        file=path, hint="a run log is never rewritten: `metrostand archive verify` lists such logs")


def _same_unit(path: Path, run: Run, serial: str | None) -> None:
    """Refuse a ``--serial`` that contradicts the unit a registered run is filed under, given with its log or a copy
    of it: a copy is the same run of the same unit, and a certificate archive does not file one run under two."""
    if serial is None or (run.sensor is not None and run.sensor.serial == serial):
        return
    if run.sensor is None:
        raise UserError(f"--serial {serial}: this is run #{run.id}'s log, registered with no sensor", file=path,
                        hint="leave --serial out: a copy of a run log is the same run, of the unit its log records")
    raise UserError(f"--serial {serial} contradicts run #{run.id}, whose log this is: it is of {run.sensor.type} "
                    f"{run.sensor.serial}", file=path,
                    hint=f"give --serial {run.sensor.serial} or none: a copy of a run log is the same run, of the same unit")


def _copy_of(session: Any, path: Path, digest: str, serial: str | None) -> tuple[Run, list[str]] | None:
    """The run whose log ``path`` (not registered as a run) is a copy of: registered as one before, or a completed
    run with the same SHA-256 (``path`` is registered as its copy now); None if it is no copy. A ``serial`` that
    contradicts the run's unit is refused (:func:`_same_unit`)."""
    key = str(path.resolve())
    copy = session.query(RunCopy).filter_by(path=key).one_or_none()
    if copy is not None:
        _unchanged(path, digest, copy.run.sha256, f"a copy of run #{copy.run.id}")
        _same_unit(path, copy.run, serial)
        return copy.run, [f"{path}: already registered as a copy of run #{copy.run.id}"]
    run = session.query(Run).filter(Run.sha256 == digest, Run.status != "running").order_by(Run.id).first()
    if run is None:
        return None
    _same_unit(path, run, serial)
    run.copies.append(RunCopy(path=key, registered_at=now()))
    session.flush()
    return run, [f"{path}: a copy of run #{run.id} (the same SHA-256 {digest[:12]}… as {run.log_path}): one run, "
                 f"{1 + len(run.copies)} paths"]


def item_of(reader: Any, serial: str | None = None) -> tuple[str, str, str, str] | None:
    """``(type, serial, vendor, model)`` of the item a run log calibrated: the unit under test its verdict (before it, its header) names
    (``run --serial``, else its device's identity), else its stand's device in the ``sensor`` role with the
    identity recorded at the start (``serial`` overrides the reported one, or picks among several;
    a log with no such device: type ``sensor``)."""
    import yaml

    from metrostand.registry import PluginError, default_registry

    stand = yaml.safe_load(reader.attachments["stand"].decode()) or {}
    devices = reader.metadata.get("devices", {})
    unit = (reader.verdict() or {}).get("unit_under_test") or reader.run_info().get("unit_under_test") or {}
    spec = (stand.get("devices") or {}).get(unit.get("device")) or {}
    if unit.get("serial") and spec.get("kind") and serial in (None, unit["serial"]):  # the run named its unit under test
        ident = unit.get("identity") or {}
        return (spec["kind"], unit["serial"], ident.get("vendor") or "", ident.get("model") or "")
    found = []
    for name, spec in (stand.get("devices") or {}).items():
        try:
            role = default_registry().device_kind(spec.get("kind"), spec.get("plugin")).device_role
        except PluginError:
            continue
        if role == "sensor":
            ident = json.loads(devices.get(name, "{}")).get("identity", {})
            found.append((spec["kind"], ident.get("serial") or "", ident.get("vendor") or "", ident.get("model") or ""))
    if serial:
        mine = [f for f in found if f[1] == serial]
        if not mine and len(found) > 1:
            raise UserError(f"--serial {serial}: none of its sensors ({', '.join(f[1] or '?' for f in found)}) reports it",
                            file=reader.path, hint="give the serial of one of them")
        kind, _, vendor, model = (mine or found or [("sensor", "", "", "")])[0]
        return (kind, serial, vendor, model)
    if len(found) > 1:
        raise UserError(f"has {len(found)} sensors ({', '.join(f[1] or '?' for f in found)})", file=reader.path,
                        hint="say which one is the item with --serial")
    if found and not found[0][1]:
        raise UserError("its sensor reported no serial number", file=reader.path, hint="give it with --serial")
    return found[0] if found else None


def sensor_row(session: Any, sensor_type: str, serial: str, vendor: str = "", model: str = "") -> Sensor:
    row = session.query(Sensor).filter_by(type=sensor_type, serial=serial).one_or_none()
    if row is None:
        row = Sensor(type=sensor_type, serial=serial, vendor=vendor or None, model=model or None)
        session.add(row)
        session.flush()
    return row


def _analysis_documents(reader: Any) -> list[tuple[str, dict[str, Any]]]:
    out = []
    for topic in reader.topics():
        if topic.startswith("/analysis/"):
            docs = [d for d in reader.iter_topic(topic) if isinstance(d, dict) and d.get("format") in SENSOR_TYPES]
            out += [(topic, docs[-1])] if docs else []
    return out


def _utc_ns(ns: Any) -> datetime | None:
    return datetime.fromtimestamp(int(ns) / 1e9, timezone.utc) if isinstance(ns, int) else None


# -- calibrations ------------------------------------------------------------------------------

def suspect_of(doc: dict[str, Any], budget: dict[str, Any] | None = None) -> str | None:
    """What a calibration's own checks reject: the statement of its budget made with ``--accept-suspect``, or that
    the calibration document's ``checks`` failed (``calibrate``'s SUSPECT exit 3); None when neither."""
    if budget is not None and budget.get("suspect"):
        return str(budget["suspect"]["statement"])
    if (doc.get("checks") or {}).get("ok") is False:
        return "the calibration fails its checks (metrostand calibrate: SUSPECT RESULT; the document's checks)"
    return None


def same_result(session: Any, doc: dict[str, Any]) -> Calibration | None:
    """The registered calibration without a run log whose every quantity has the value ``doc`` gives (None if none):
    the same fit of the same data, as ``calibrate``'s document and a budget's ``analysis.result`` of one data set
    are (they differ in what they add: the checks, the solve time)."""
    values = {q.parameter: q.value for q in quantities(doc)}
    for cal in session.query(Calibration).filter_by(format=doc["format"], run_id=None).order_by(Calibration.id):
        if {r.parameter: r.value for r in cal.results} == values:
            return cal
    return None


def register_calibration(session: Any, doc: dict[str, Any], source: str, *, run: Run | None, sensor: Sensor | None,
                         when: datetime | None = None, budget: dict[str, Any] | None = None) -> tuple[Calibration, str]:
    """Register one calibration document with its quantities, uncertainties from ``budget`` where it has them
    (once: a document already there is named); returns its row (the one already there) and a line saying what was done."""
    digest = doc_hash(doc)
    old = session.query(Calibration).filter_by(doc_sha256=digest).one_or_none()
    if old is not None:
        return old, f"{source}: already registered as calibration #{old.id}"
    same = same_result(session, doc) if run is None else None
    if same is not None:
        return same, f"{source}: already registered as calibration #{same.id} (the same result)"
    if sensor is None:
        raise UserError("no sensor to file it under", file=source.partition("#")[0], hint="give the item's serial with --serial")
    cal = Calibration(format=doc["format"], doc_sha256=digest, source=source, run=run, sensor=sensor, registered_at=now(),
                      calibrated_at=(run.started_at if run is not None and run.started_at else None) or when or now(),
                      suspect=suspect_of(doc, budget))
    cal.results = [Result(parameter=q.parameter, unit=q.unit, value=q.value, sigma=q.sigma, u=q.u, u_source=q.u_source,
                          expanded=q.expanded, k=q.k) for q in quantities(doc, budget)]
    session.add(cal)
    session.flush()
    return cal, f"{source}: calibration #{cal.id} of {sensor.type} {sensor.serial}, {len(cal.results)} quantities"


def register_calibration_file(session: Any, path: Path, *, serial: str | None, sensor_type: str | None,
                              run: str | None) -> list[str]:
    try:
        doc = json.loads(read_text(path, "JSON"))
    except json.JSONDecodeError as exc:
        raise UserError(f"not a JSON file ({exc.msg})", file=path, line=exc.lineno, col=exc.colno) from None
    if isinstance(doc, dict) and doc.get("format") == BUDGET_FORMAT:
        return register_budget_file(session, path, doc, serial=serial, run=run)
    if not isinstance(doc, dict) or doc.get("format") not in SENSOR_TYPES:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise UserError(f"not a calibration document (format {got!r})", file=path,
                        hint=f"give a calibration or budget written by metrostand ({', '.join([*SENSOR_TYPES, BUDGET_FORMAT])})")
    check_format(doc, path)
    lines: list[str] = []
    row = None
    log = Path(run) if run else _owning_log(path)
    if log is not None:
        row, lines = register_run(session, log, serial=serial)
    sensor = row.sensor if row is not None and row.sensor is not None else None
    if sensor is None and serial:
        sensor = sensor_row(session, sensor_type or SENSOR_TYPES[doc["format"]], serial)
    when = datetime.fromtimestamp(path.stat().st_mtime, timezone.utc)
    return lines + [register_calibration(session, doc, str(path.resolve()), run=row, sensor=sensor, when=when)[1]]


def check_format(doc: dict[str, Any], path: Path) -> None:
    """A UserError naming the first field of the calibration document ``doc`` (the file ``path``) that its format's
    schema (``schemas/<format>.schema.json``) rejects: a parameter of the format missing (``parameters.fovs.2: no f``),
    a wrong value; the archive files no calibration it could not read in full."""
    fmt = doc["format"]
    found = best_schema_error(doc, load_schema(fmt.replace("/", "-") + ".schema.json"))
    if found is None:
        return
    where, err = found
    if err.validator == "required" and isinstance(err.instance, dict):
        missing = [k for k in err.validator_value if k not in err.instance]
        what = f"{where}: no {', '.join(missing)} (required by {fmt})"
    else:
        what = f"{where}: {err.message}"
    raise UserError(what, file=path, hint=f"give the {fmt} document as metrostand wrote it (metrostand calibrate --json)")


def register_budget_file(session: Any, path: Path, doc: dict[str, Any], *, serial: str | None, run: str | None) -> list[str]:
    """A budget gives the combined and expanded uncertainties of the calibration it was made for: the calibration
    of its run log (found by ``--run``, the results folder, its recorded path or its SHA-256 among registered runs;
    registered first if needed), else its own result filed under ``--serial``."""
    result = (doc.get("analysis") or {}).get("result")
    if not isinstance(result, dict) or result.get("format") not in SENSOR_TYPES:
        raise UserError("a budget without a calibration result the archive reads (analysis.result)", file=path,
                        hint=f"give a budget of a {' or '.join(SENSOR_TYPES)} calibration")
    data, lines = doc.get("data") or {}, []
    recorded = Path(data["path"]) if data.get("kind") == "run_log" and data.get("path") else None
    log = Path(run) if run else _owning_log(path) or (recorded if recorded is not None and recorded.is_file() else None)
    if log is not None:
        row, lines = register_run(session, log, serial=serial)
    else:
        row = session.query(Run).filter_by(sha256=data.get("sha256")).first() if data.get("sha256") else None
    if row is not None and data.get("sha256") and row.sha256 != data["sha256"]:
        raise UserError(f"is the budget of another run log (SHA-256 {data['sha256'][:12]}…, run #{row.id} has {row.sha256[:12]}…)",
                        file=path, hint="give the run log it was made from with --run")
    same = same_result(session, result) if row is None else None  # the calibration document of the same data, if filed
    cals = ([c for c in row.calibrations if c.format == result["format"]] if row is not None
            else [same] if same is not None and same.budget_sha256 is None else [])
    digest = sha256_of(path)
    if not cals:
        sensor = row.sensor if row is not None else sensor_row(session, SENSOR_TYPES[result["format"]], serial) if serial else None
        when = datetime.fromtimestamp(path.stat().st_mtime, timezone.utc)
        cal, line = register_calibration(session, result, str(path.resolve()), run=row, sensor=sensor, when=when, budget=doc)
        lines.append(line)
    else:
        cal = max(cals, key=lambda c: c.id)
        if cal.budget_sha256 == digest:
            return lines + [f"{path}: already registered as the budget of calibration #{cal.id}"]
        _apply_budget(cal, result, doc, path)
        cal.suspect = suspect_of(result, doc) or cal.suspect
        n = sum(r.u_source == "budget" for r in cal.results)
        lines.append(f"{path}: budget of calibration #{cal.id}: u from the budget for {n} of {len(cal.results)} quantities")
    cal.budget_source, cal.budget_sha256 = str(path.resolve()), digest
    if data.get("kind") == "dataset":
        cal.data_path, cal.data_files, cal.data_sha256 = _dataset_of(data, path)
    return lines


def _dataset_of(data: dict[str, Any], path: Path) -> tuple[str, str, str]:
    """A budget's data set as the archive files it: descriptor, the manifest's names (JSON) and SHA-256, checked against
    the files now (the data set's SHA-256 is that of its manifest, :func:`metrostand.formats.manifest_sha256`)."""
    from metrostand.formats import dataset_sha256

    desc = Path(data["path"])
    desc = desc / "dataset.yaml" if desc.is_dir() else desc
    names = [e["name"] for e in data.get("manifest") or []]
    try:
        now = dataset_sha256(desc, names)
    except OSError as exc:
        raise UserError(f"its data set {desc} cannot be read ({exc.strerror}: {exc.filename})", file=path,
                        hint="register it where its data set is (run from the folder it was budgeted in)") from None
    if not names or now != data["sha256"]:
        raise UserError(f"its data set {desc} changed since it was budgeted (SHA-256 of its manifest {data['sha256'][:12]}…, "
                        f"now {now[:12]}…)", file=path, hint="budget the data set again")
    return str(desc.resolve()), json.dumps(names), now


def _apply_budget(cal: Calibration, result: dict[str, Any], budget: dict[str, Any], path: Path) -> None:
    """Replace the calibration's uncertainties with the budget's, after checking that it budgets the same values."""
    new = {q.parameter: q for q in quantities(result, budget)}
    for r in cal.results:
        q = new.get(r.parameter)
        if q is None or q.u_source != "budget":
            continue
        if abs(q.value - r.value) > 1e-3 * (q.u or 0.0):
            raise UserError(f"budgets {r.parameter} = {q.value:.10g}, the registered calibration #{cal.id} has {r.value:.10g}",
                            file=path, hint="it is the budget of another calibration: give its run log with --run")
        r.u, r.u_source, r.expanded, r.k = q.u, q.u_source, q.expanded, q.k


def _owning_log(path: Path) -> Path | None:
    """The run log whose results folder holds ``path`` (``runs/a/x`` → ``runs/a.mcap``), if there is one."""
    log = path.resolve().parent.with_suffix(".mcap")
    return log if log.is_file() else None


# -- certificates ------------------------------------------------------------------------------

def register_certificate(session: Any, path: Path, *, run: str | None) -> str:
    key, digest = str(path.resolve()), sha256_of(path)
    old = session.query(Certificate).filter_by(path=key).one_or_none()
    if old is not None:
        if old.sha256 != digest:
            raise UserError(f"changed since it was registered as certificate #{old.id}", file=path,
                            hint="a new issue of a certificate is a new file: give it a new name")
        return f"{path}: already registered as certificate #{old.id}"
    log = Path(run) if run else _owning_log(path)
    row = register_run(session, log)[0] if log is not None else _run_quoted_in(session, path)
    if row is None:
        raise UserError("cannot tell which run it certifies (not in a run's results folder, quotes no registered run log's "
                        "SHA-256)", file=path, hint="give the run log with --run")
    cal = max(row.calibrations, key=lambda c: c.id, default=None)
    cert = Certificate(path=key, sha256=digest, media_type=MEDIA_TYPES[path.suffix.lower()], run_id=row.id,
                       calibration=cal, registered_at=now())
    session.add(cert)
    session.flush()
    return f"{path}: certificate #{cert.id} of run #{row.id}" + (f", calibration #{cal.id}" if cal else "")


def _run_quoted_in(session: Any, path: Path) -> Run | None:
    """The registered run whose log's SHA-256 the certificate ``path`` names (:data:`QUOTED_RUN`; an older
    certificate without it: whose SHA-256 appears in its bytes), None if none."""
    data = path.read_bytes()
    named = QUOTED_RUN.search(data)
    if named:
        digest = named.group(1).decode("ascii")
        row = session.query(Run).filter_by(sha256=digest).order_by(Run.id).first()  # one run whatever its paths
        if row is None:
            raise UserError(f"certifies the run log with SHA-256 {digest[:12]}…, which is not registered", file=path,
                            hint="register that run log first (give it in the same archive add) or give it with --run")
        return row
    for row in session.query(Run).filter(Run.sha256.is_not(None)):
        if row.sha256.encode() in data:
            return row
    return None
