"""``metrostand budget`` and ``metrostand certificate`` (imports stay inside the run functions)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from metrostand.errors import SuspectResult, UserError, read_document
from metrostand.hooks import Command
from metrostand.options import integer, output_file, output_folder

from .names import ACCEPT_SUSPECT, ACCEPT_UNTRACEABLE, FORMAT

DEFAULT_FORMAT = "multifov-dataset/1"  # run logs of no device kind a model budgets: the flagship analysis


def provenance(path: str | Path, metadata: dict[str, dict[str, str]] | None, files: list[Any] = ()) -> dict[str, Any]:
    """What the budget records of its data: path, SHA-256 and, for a run log (``metadata``: its metadata, as
    :func:`run_log` read it), the run's metadata and the devices' identities as they reported them. A run log's
    SHA-256 is the file's; a data set's (``files``: those it was read from) that of its ``manifest``, the descriptor
    and every file it references with each one's SHA-256 (:func:`metrostand.formats.manifest_sha256`), and whether
    it is ``simulated`` (its descriptor holds a simulator's ``simulation`` block)."""
    from metrostand.formats import descriptor, manifest, manifest_sha256
    from metrostand.runlog import sha256_of

    p = Path(path)
    out: dict[str, Any] = {"path": str(p), "kind": "run_log" if p.suffix.lower() == ".mcap" else "dataset"}
    if out["kind"] == "dataset":
        desc = descriptor(p)
        out["manifest"] = manifest(desc.file, files)
        out["sha256"] = manifest_sha256(out["manifest"])
        out["simulated"] = isinstance(desc.doc, dict) and "simulation" in desc.doc  # a simulator's hidden truth
        return out
    meta = metadata or {}
    out["sha256"] = sha256_of(p)
    out["run"] = {k: json.loads(v) for k, v in meta.get("run", {}).items()}
    out["devices"] = {k: json.loads(v).get("identity", {}) for k, v in meta.get("devices", {}).items()}
    return out


def run_log(path: str | Path) -> Any:
    """The run log at ``path`` read once (its :class:`~metrostand.runlog.RunLogReader`), its run header checked (a log
    without one says so, before its format is guessed): its metadata, its stand for the format, and for a model that
    takes it (``UncertaintyModel.takes_reader``) the data. The reader holds the whole log: the budget lets it go
    once the model has its data, before the Monte Carlo runs."""
    from metrostand.runlog import RunLogReader

    reader = RunLogReader(path)
    reader.require_run()
    return reader


# -- budget -----------------------------------------------------------------------------------------
def _budget_configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("data", help="data set descriptor (.yaml) or run log (.mcap); the analysis follows its format")
    p.add_argument("--stand", required=True, help="stand file declaring the Type B inputs (uncertainty.inputs)")
    p.add_argument("--json", type=output_file, required=True, help="write the budget document here (metrostand-budget/1)")
    p.add_argument("--mc", action="store_true", help="also propagate by adaptive Monte Carlo (JCGM 101 §7.9) and compare")
    p.add_argument("--mc-batch", type=integer(1), default=10_000, metavar="N",
                   help="trials per batch of the adaptive procedure (JCGM 101: 10000)")
    p.add_argument("--mc-max", type=integer(1), default=200_000, metavar="N", help="stop after this many trials")
    p.add_argument("--n-dig", type=integer(1, 3), default=2, metavar="N",
                   help="significant digits of u that the Monte Carlo must stabilise (JCGM 101 §7.9.2)")
    p.add_argument("--seed", type=integer(0), default=0)
    p.add_argument("--workers", type=integer(1), default=None, help="processes for the Monte Carlo (default: all cores)")
    _accept_suspect(p, "budget it anyway, the failed check or the points missing stated in the budget (and on its certificate)")


def _accept_suspect(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(ACCEPT_SUSPECT, action="store_true",
                   help=f"a calibration that fails its checks (calibrate's SUSPECT exit 3) or an incomplete run log: {what}")


def suspect_statement(problem: Any, reader: Any, partial: UserError | None, data: str) -> dict[str, Any] | None:
    """What the data's own checks reject, None when nothing: the calibration's failed checks (``failed_checks`` of the
    budget problem, the sensor plugin's checks that ``calibrate`` runs) and, for a run log (``reader``), the points
    missing (``partial``: its :meth:`~metrostand.runlog.RunLogReader.partial`; ``points``: recorded, planned, planned
    None when the log does not say); ``remedy``: what to do about it
    (``data``: the data's path, as the remedy names it)."""
    failed = list(getattr(problem, "failed_checks", []))
    points = None
    parts = [f"the calibration fails its checks: {'; '.join(failed)}"] if failed else []
    todo = [f"look at the data (`metrostand diagnose {data} --json DIAGNOSIS.json`)"] if failed else []
    if partial is not None:
        n, m = reader.point_count(), reader.planned_points()
        points = {"recorded": n, "planned": m}
        parts.append(f"the run log holds {n} of {m if m is not None else 'an unrecorded number of'} points its run "
                     f"planned: {partial.what}")
        todo.append(f"complete the run ({partial.hint})")
    if not parts:
        return None
    return {"statement": "; ".join(parts), "failed_checks": failed, "points": points, "remedy": "; ".join(todo)}


def refuse_suspect(suspect: dict[str, Any], file: str | Path, command: str, todo: str) -> None:
    """Raise the exit-3 refusal of a ``suspect`` result (:func:`suspect_statement`) for ``command``."""
    raise SuspectResult(f"SUSPECT: {suspect['statement']}",
                        file=file, hint=f"{todo}, or give {command} {ACCEPT_SUSPECT} to {command} it with that stated")


def budget_document(data: str, stand_path: str, *, mc: bool = False, batch: int = 10_000, max_trials: int = 200_000,
                    n_dig: int = 2, seed: int = 0, workers: int | None = None,
                    warn: Any = None, accept_suspect: bool = False) -> dict[str, Any]:
    """The ``metrostand-budget/1`` document of ``data`` with the Type B inputs of the stand at ``stand_path``; a
    result its own checks reject (:func:`suspect_statement`) is refused (exit 3) unless ``accept_suspect``, which
    records what they found (``suspect``)."""
    from metrostand.registry import default_registry
    from metrostand.runlog import sha256_of
    from metrostand.session import versions
    from metrostand.stand import load_stand

    from . import budget as B
    from .inputs import stand_inputs

    reader = run_log(data) if Path(data).suffix.lower() == ".mcap" else None
    metadata, stand_file = (reader.metadata, reader.attachments["stand"]) if reader is not None else (None, None)
    registry = default_registry()
    stand = load_stand(stand_path, registry)
    stand_sha256 = sha256_of(stand.path)
    recorded = recorded_stand(stand, metadata, stand_file, stand_sha256) if reader is not None else None
    model = _model(data, registry.all("uncertainty_models"), stand_file)
    inputs = stand_inputs(stand, model.quantities)
    log = reader
    partial = reader.partial() if reader is not None else None
    if partial is not None and warn is not None:  # the budget states the points missing itself (suspect), not twice
        warn = _without(warn, partial.what)
    if not model.takes_reader:
        reader = None  # let go before the model reads the log itself
    problem = model.load(data, warn, reader=reader) if reader is not None else model.load(data, warn)
    suspect = suspect_statement(problem, log, partial, data)
    reader = log = None  # the model has its data: the log is let go before the Monte Carlo
    if suspect is not None and not accept_suspect:
        refuse_suspect(suspect, data, "budget", suspect["remedy"])
    if hasattr(problem, "default_inputs"):  # what the stand should declare and does not: assumed, noted on the budget
        inputs = inputs + problem.default_inputs(inputs)
    linear = B.linear_budget(problem, inputs)
    doc: dict[str, Any] = {"format": FORMAT, "data": {**provenance(data, metadata, getattr(problem, "data_files", [])), "format": model.format},
                           "stand": {"path": str(stand.path), "name": stand.name, "sha256": stand_sha256,
                                     "recorded": recorded, "simulated": sorted(n for n, k in stand.kinds.items() if k.simulated)},
                           "inputs": [x.as_dict() for x in inputs], "coverage_probability": B.COVERAGE,
                           "measurands": linear, "analysis": problem.describe(), "software": versions(registry),
                           "monte_carlo": None, "comparison": None, "suspect": suspect}
    if mc:
        doc["monte_carlo"] = B.adaptive_monte_carlo(problem, inputs, n_dig=n_dig, batch=batch, max_trials=max_trials,
                                                    seed=seed, workers=workers)
        doc["comparison"] = B.compare(linear, doc["monte_carlo"])
    return doc


def recorded_stand(stand: Any, metadata: dict[str, dict[str, str]], recorded: bytes, sha256: str) -> dict[str, Any]:
    """The stand given (``stand``: loaded; ``sha256``: its file's) against the one a run log recorded (its ``run``
    metadata, its stand attachment ``recorded``): another stand by name is refused (a UserError: the run log was
    measured on that one); the same stand in another version (a newer file, a recalibrated reference) is taken, and
    the budget records the ``sha256`` of the recorded file, whether they are ``identical`` and which Type B inputs
    (by ``id``) are ``changed``, ``added`` or ``removed`` against the recorded file's."""
    import hashlib

    import yaml

    name = json.loads(metadata.get("run", {}).get("stand_name", "null"))
    if name is not None and name != stand.name:
        line, col = stand.marks.at(("name",), key=True)
        raise UserError(f"stand {stand.name!r} is not the stand the run log recorded ({name!r})", file=stand.path,
                        line=line, col=col,
                        hint=f"give the stand file of {name} (the run's, or a newer version of it): the Type B inputs "
                             "are those of the stand that made the measurement")
    digest = hashlib.sha256(recorded).hexdigest()
    mine = _inputs(stand.data)
    theirs = _inputs(yaml.safe_load(recorded))
    return {"sha256": digest, "identical": digest == sha256,
            "changed": sorted(k for k in mine.keys() & theirs.keys() if mine[k] != theirs[k]),
            "added": sorted(mine.keys() - theirs.keys()), "removed": sorted(theirs.keys() - mine.keys())}


def _inputs(doc: Any) -> dict[str, Any]:
    """A stand document's Type B inputs by id."""
    entries = ((doc or {}).get("uncertainty") or {}).get("inputs") or [] if isinstance(doc, dict) else []
    return {str(e.get("id")): e for e in entries if isinstance(e, dict)}


def _without(warn: Any, text: str) -> Any:
    """``warn`` passing on every warning but those that hold ``text``."""
    return lambda t: None if text in t else warn(t)


def _model(data: str, models: dict[str, Any], stand_file: bytes | None) -> Any:
    """The uncertainty model of ``data``: a data set's by its descriptor's ``format:`` (read once), a run log's
    (``stand_file``: its stand attachment; None for a data set) by its stand's device kinds
    (:func:`metrostand.formats.first_known`), :data:`DEFAULT_FORMAT`'s for a run log of no kind a model budgets; a
    data set whose descriptor names no format is refused, listing the data set formats known."""
    from metrostand.formats import RUN_LOG, descriptor, first_known

    if stand_file is not None:
        fmt = DEFAULT_FORMAT
        model = first_known(data, models, stand=stand_file) or models.get(fmt)
    else:
        desc = descriptor(data)
        fmt = desc.format
        if not fmt and isinstance(desc.doc, dict):  # a descriptor naming none is refused: any model's guess would be a wrong one
            known = ", ".join(sorted(f for f in models if not f.startswith(RUN_LOG))) or "none"
            raise UserError(f"format: the data set names no format (known: {known})", file=desc.file, line=1, col=1,
                            hint="add the line 'format: FORMAT', FORMAT its data's format (one of the known)")
        fmt = fmt or DEFAULT_FORMAT  # not a descriptor readable as YAML: the default's reader says where and why
        model = models.get(fmt)
    if model is None:
        known = ", ".join(sorted(models)) or "none"
        raise UserError(f"no installed plugin computes the budget of {fmt} data (known: {known})", file=data)
    return model


def _budget_run(args: argparse.Namespace) -> int:
    doc = budget_document(args.data, args.stand, mc=args.mc, batch=args.mc_batch, max_trials=args.mc_max,
                          n_dig=args.n_dig, seed=args.seed, workers=args.workers,
                          warn=lambda t: print(f"metrostand budget: warning: {t}", file=sys.stderr),
                          accept_suspect=args.accept_suspect)
    if doc["suspect"] is not None:
        print(f"metrostand budget: warning: SUSPECT, budgeted on request ({ACCEPT_SUSPECT}): {doc['suspect']['statement']}",
              file=sys.stderr)
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(doc, indent=1, allow_nan=False), encoding="utf-8")
    from .certificate import calibration_tables, shown

    for m in doc["measurands"]:
        deg = f" ({shown(m['value'], m['unit'])[0]:.10g} {shown(1.0, m['unit'])[1]})" if shown(1.0, m["unit"])[1] != m["unit"] else ""
        print(f"{m['key']:>14} = {m['value']:.10g} {m['unit']}{deg}: u_A {m['type_a']['standard_uncertainty']:.3g}, "
              f"u_c {m['combined_standard_uncertainty']:.3g}, k {m['coverage_factor']:.3f}, U {m['expanded_uncertainty']:.3g}")
    for t in calibration_tables(doc):  # as the certificate states them
        print(t["caption"])
        for row in t["rows"]:
            print("  " + "  ".join(f"{c:>12}" for c in row))
    if doc["comparison"] is not None:
        mc = doc["monte_carlo"]
        bad = [c["key"] for c in doc["comparison"] if not c["agree"]]
        print(f"Monte Carlo: {mc['trials']} trials in {mc['batches']} batches ({'stable' if mc['converged'] else 'NOT stable'}); "
              f"linear and Monte Carlo disagree beyond JCGM 101's tolerance for: {', '.join(bad) or 'none'}")
    print(f"-> {args.json}")
    return 0


# -- certificate ------------------------------------------------------------------------------------
def _certificate_configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("budget", help="budget document (metrostand budget --json)")
    p.add_argument("--lab", required=True, help="lab profile (YAML: lab, signatory, procedure; docs/uncertainty.md)")
    p.add_argument("--customer", help="customer file (YAML: customer, tolerances, decision_rule)")
    p.add_argument("--out", type=output_folder, required=True, help="write certificate.pdf and certificate.html into this directory")
    _accept_suspect(p, "certify its budget (made with budget --accept-suspect), the finding stated prominently on the certificate")
    p.add_argument(ACCEPT_UNTRACEABLE, action="store_true",
                   help="a budget of a simulated stand or of Type B inputs that name no certificate (assumed values): certify "
                        "it anyway, 'NOT TRACEABLE' and why stated prominently on the certificate")


def complete(budget: dict[str, Any], path: str) -> None:
    """A UserError naming the first measurand that the budget's analysis reports (its uncertainty model's
    ``measurand_keys``) and the budget (at ``path``) lacks: a certificate states every result of the calibration."""
    from metrostand.registry import default_registry

    model = default_registry().all("uncertainty_models").get(budget["data"].get("format"))
    have = {m["key"] for m in budget["measurands"]}
    missing = [k for k in (model.measurand_keys(budget) if model is not None and model.measurand_keys else []) if k not in have]
    if missing:
        raise UserError(f"measurands: no {', '.join(missing)} (its calibration reports {len(have) + len(missing)} "
                        f"measurands, the budget has {len(have)})", file=path,
                        hint="give the budget as metrostand budget wrote it, or budget the data again")


def _certificate_run(args: argparse.Namespace) -> int:
    from .certificate import CUSTOMER_SCHEMA, LAB_SCHEMA, check_budget, read_profile, untraceable, write_certificate

    budget = read_document(args.budget, FORMAT, "give the JSON that metrostand budget wrote")[0]
    try:
        checked = check_budget(budget)
    except UserError as exc:
        exc.file = args.budget
        raise
    complete(budget, args.budget)
    if budget["suspect"] is not None and not args.accept_suspect:
        refuse_suspect(budget["suspect"], args.budget, "certificate", "a certificate states what the data support: "
                                                                      "repeat the calibration")
    lab = read_profile(args.lab, LAB_SCHEMA)[0]
    customer, marks = read_profile(args.customer, CUSTOMER_SCHEMA) if args.customer else (None, None)
    cert = checked.for_customer(customer, marks)  # the customer's tolerances name the budget's measurands
    if (why := untraceable(budget)) and not args.accept_untraceable:
        raise SuspectResult(f"NOT TRACEABLE: {'; '.join(why)}", file=args.budget,
                            hint="a certificate states a measurement of a physical unit traceable to the SI: calibrate on "
                                 "a physical stand whose Type B inputs name their certificates (uncertainty.inputs[]."
                                 f"certificate), or give certificate {ACCEPT_UNTRACEABLE} to issue it with that stated")
    paths = write_certificate(cert, lab, args.out)
    print(f"certificate -> {paths['pdf']}, {paths['html']}")
    return 0


COMMANDS = [Command("budget", "uncertainty budget (JCGM 100, optionally JCGM 101 Monte Carlo) of a calibration",
                    _budget_configure, _budget_run),
            Command("certificate", "calibration certificate (PDF and HTML) from a budget document", _certificate_configure,
                    _certificate_run)]
