"""``validate --stand`` and ``run --dry-run`` judge a procedure on a stand alike: the same limits from the same code.

Every shipped procedure against every shipped stand (the pairs the README and docs use among them): validate
exits 0 exactly when the dry run does, and both refuse with the same first line when they refuse.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from metrostand import cli

REPO = Path(__file__).resolve().parents[1]
PROCEDURES = sorted((REPO / "procedures").glob("*.yaml"))
STANDS = sorted((REPO / "procedures" / "stands").glob("*.yaml"))


def _documented_pairs() -> set[tuple[str, str]]:
    """(procedure, stand) file names of every ``procedures/P.yaml ... --stand procedures/stands/S.yaml`` in README and docs."""
    import re

    pat = re.compile(r"procedures/(\w+\.yaml)[^\n`|]*?--stand procedures/stands/(\w+\.yaml)")
    texts = [(REPO / "README.md").read_text()] + [p.read_text() for p in (REPO / "docs").glob("*.md")]
    return {m.groups() for t in texts for m in pat.finditer(t)}


def _status(capsys, *argv: str) -> tuple[int, str]:
    status = cli.main(list(argv))
    err = capsys.readouterr().err.strip().splitlines()
    return status, err[0].split(": ", 1)[1] if err else ""


def test_docs_name_pairs_of_shipped_files():
    pairs = _documented_pairs()
    assert ("imu_rate.yaml", "sim_imu.yaml") in pairs  # the pair of the QA finding
    names = {p.name for p in PROCEDURES}, {s.name for s in STANDS}
    assert all(p in names[0] and s in names[1] for p, s in pairs), pairs


@pytest.mark.parametrize("proc", PROCEDURES, ids=lambda p: p.stem)
@pytest.mark.parametrize("stand", STANDS, ids=lambda p: p.stem)
def test_validate_agrees_with_dry_run(proc, stand, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    checked, why = _status(capsys, "validate", str(proc), "--stand", str(stand))
    planned, why_run = _status(capsys, "run", str(proc), "--stand", str(stand), "--dry-run", "--seed", "1")
    assert (checked, why) == (planned, why_run.replace("metrostand run", "metrostand validate"))
    if (proc.name, stand.name) in _documented_pairs():
        assert checked == 0, why


@pytest.mark.parametrize("rate, side", [(500, "rate 500 deg/s above the limit of 400 deg/s"),
                                        (-500, "rate -500 deg/s below the limit of -400 deg/s")])
def test_rate_refusal_says_above_or_below_by_sign(rate, side, capsys):
    status, why = _status(capsys, "validate", str(REPO / "procedures" / "imu_rate.yaml"), "--stand",
                          str(REPO / "procedures" / "stands" / "sim_imu.yaml"), "--set", f"rates=[{rate}]")
    assert status == 2 and side in why, why
