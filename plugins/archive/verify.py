"""``archive verify``: re-hash every registered file (each run log path: the run's and its copies'; calibration
documents, budgets, certificates, data sets) and name those that changed or vanished."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import json

from metrostand.formats import dataset_sha256
from metrostand.runlog import sha256_of

from .models import Calibration, Certificate, Run, RunCopy
from .results import doc_hash


@dataclass
class Report:
    checked: int = 0
    ok: int = 0
    running: int = 0
    problems: list[str] = field(default_factory=list)


def verify(session: Any) -> Report:
    """Every registered file hashed again: run logs, calibration documents registered from a JSON file (the SHA-256 of
    the document in canonical JSON, as registered), the budgets that gave calibrations their uncertainties,
    certificates and data sets (its manifest: the descriptor and every file it references,
    :func:`metrostand.formats.dataset_sha256`)."""
    rep = Report()
    cals = session.query(Calibration).order_by(Calibration.id).all()
    files = [("run", r.id, r.log_path, r.sha256, r.status == "running", sha256_of) for r in session.query(Run).order_by(Run.id)]
    files += [("copy of run", c.run_id, c.path, c.run.sha256, False, sha256_of) for c in session.query(RunCopy).order_by(RunCopy.id)]
    files += [("certificate", c.id, c.path, c.sha256, False, sha256_of)
              for c in session.query(Certificate).order_by(Certificate.id)]
    files += [("calibration", c.id, c.source, c.doc_sha256, False, _document_hash) for c in cals
              if "#" not in c.source and c.source != c.budget_source]  # a run log's (RUN.mcap#/analysis/x): the log's hash
    files += [("budget of calibration", c.id, c.budget_source, c.budget_sha256, False, sha256_of) for c in cals if c.budget_source]
    files += [("data set of calibration", c.id, c.data_path, c.data_sha256, False, _manifest_hash(json.loads(c.data_files)))
              for c in cals if c.data_path is not None]
    for what, ident, path, digest, running, hash_of in files:
        rep.checked += 1
        p = Path(path)
        if running:
            rep.running += 1
        elif not p.is_file():
            rep.problems.append(f"VANISHED {what} #{ident}: {path}")
        elif (now := hash_of(p)) != digest:
            rep.problems.append(f"CHANGED {what} #{ident}: {path} (SHA-256 registered {digest}, now {now})")
        else:
            rep.ok += 1
    return rep


def _document_hash(path: Path) -> str:
    """The SHA-256 of the JSON document at ``path`` in canonical JSON (as :func:`.results.doc_hash` registered it);
    a file that no longer reads as JSON is changed."""
    try:
        return doc_hash(json.loads(path.read_text(encoding="utf-8")))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return f"unreadable ({type(exc).__name__})"


def _manifest_hash(names: list[str]) -> Any:
    """The hash function of a data set with the manifest ``names``: a file of it that vanished is a changed data set."""
    def hash_of(desc: Path) -> str:
        try:
            return dataset_sha256(desc, names)
        except OSError as exc:
            return f"unreadable ({exc.filename} {exc.strerror})"

    return hash_of
