"""A stage configured faster than the stand's safety block allows is refused before the run."""
from __future__ import annotations

import pytest

from metrostand.registry import Registry
from metrostand.stand import build_stand, load_stand
from metrostand.validation import ValidationFailed

STAND = """name: too_fast
devices:
  turntable:
    kind: turntable
    plugin: sim
    settings:
      axes:
        outer: {max_rate_deg_s: 30}
  star: {kind: light_source, plugin: sim}
safety:
  turntable:
    outer: {min_deg: -10, max_deg: 10, max_rate_deg_s: 20}
"""


def test_stage_faster_than_the_safety_limit_is_refused_with_file_line_and_field(tmp_path):
    path = tmp_path / "stand.yaml"
    path.write_text(STAND)
    with pytest.raises(ValidationFailed) as err:
        build_stand(load_stand(path, Registry()), seed=1)
    msg = str(err.value)
    assert f"{path}:12:" in msg and "safety.turntable.outer.max_rate_deg_s" in msg and "30 deg/s" in msg and "20 deg/s" in msg


def test_stage_within_the_safety_limit_builds(tmp_path):
    path = tmp_path / "stand.yaml"
    path.write_text(STAND.replace("max_rate_deg_s: 30", "max_rate_deg_s: 15"))
    build_stand(load_stand(path, Registry()), seed=1).close()
