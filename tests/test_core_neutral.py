"""core/ is sensor-neutral: no FOV, spot, star, centroid or pixel concept in its code or docstrings (issue 11).

Those belong to the multi-FOV plugin (plugins/multifov: the ``spots`` channel, ``select_fov``, the
``nominal.multifov`` section) and to the plugins that use it.
"""
from __future__ import annotations

import re
from pathlib import Path

CORE = Path(__file__).resolve().parents[1] / "core"
CONCEPTS = re.compile(r"fov|spot|\bstars?\b|\bstar[_ -]|centroid|pixel|_px\b|\bpx\b", re.IGNORECASE)


def test_core_names_no_star_sensor_concept():
    files = sorted(CORE.rglob("*.py"))
    assert len(files) > 20
    hits = [f"{path.relative_to(CORE.parent)}:{n}: {line.strip()}"
            for path in files for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
            if CONCEPTS.search(line)]
    assert hits == [], "\n".join(hits)


def test_the_check_finds_such_concepts():
    for line in ("def select_fov(", "spots: list", "a star sensor", "star_simulator", "u_px", "the centroid", "pixels", "in px"):
        assert CONCEPTS.search(line), line
    for line in ("run_start", "restart", "started", "startup"):
        assert not CONCEPTS.search(line), line
