"""``archive verify``: re-hash every registered run log (each of its paths: the run's and its copies') and certificate
and name those that changed or vanished."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from metrostand.runlog import sha256_of

from .models import Certificate, Run, RunCopy


@dataclass
class Report:
    checked: int = 0
    ok: int = 0
    running: int = 0
    problems: list[str] = field(default_factory=list)


def verify(session: Any) -> Report:
    rep = Report()
    files = [("run", r.id, r.log_path, r.sha256, r.status == "running") for r in session.query(Run).order_by(Run.id)]
    files += [("copy of run", c.run_id, c.path, c.run.sha256, False) for c in session.query(RunCopy).order_by(RunCopy.id)]
    files += [("certificate", c.id, c.path, c.sha256, False) for c in session.query(Certificate).order_by(Certificate.id)]
    for what, ident, path, digest, running in files:
        rep.checked += 1
        p = Path(path)
        if running:
            rep.running += 1
        elif not p.is_file():
            rep.problems.append(f"VANISHED {what} #{ident}: {path}")
        elif (now := sha256_of(p)) != digest:
            rep.problems.append(f"CHANGED {what} #{ident}: {path} (SHA-256 registered {digest}, now {now})")
        else:
            rep.ok += 1
    return rep
