"""``archive verify``: re-hash every registered run log (each of its paths: the run's and its copies') and certificate
and name those that changed or vanished."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import json

from metrostand.formats import dataset_sha256
from metrostand.runlog import sha256_of

from .models import Calibration, Certificate, Run, RunCopy


@dataclass
class Report:
    checked: int = 0
    ok: int = 0
    running: int = 0
    problems: list[str] = field(default_factory=list)


def verify(session: Any) -> Report:
    """Every registered run log, certificate and data set (its manifest: the descriptor and every file it references,
    :func:`metrostand.formats.dataset_sha256`) hashed again."""
    rep = Report()
    files = [("run", r.id, r.log_path, r.sha256, r.status == "running", sha256_of) for r in session.query(Run).order_by(Run.id)]
    files += [("copy of run", c.run_id, c.path, c.run.sha256, False, sha256_of) for c in session.query(RunCopy).order_by(RunCopy.id)]
    files += [("certificate", c.id, c.path, c.sha256, False, sha256_of)
              for c in session.query(Certificate).order_by(Certificate.id)]
    files += [("data set of calibration", c.id, c.data_path, c.data_sha256, False, _manifest_hash(json.loads(c.data_files)))
              for c in session.query(Calibration).filter(Calibration.data_path.isnot(None)).order_by(Calibration.id)]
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


def _manifest_hash(names: list[str]) -> Any:
    """The hash function of a data set with the manifest ``names``: a file of it that vanished is a changed data set."""
    def hash_of(desc: Path) -> str:
        try:
            return dataset_sha256(desc, names)
        except OSError as exc:
            return f"unreadable ({exc.filename} {exc.strerror})"

    return hash_of
