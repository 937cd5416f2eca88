"""Where tests find the real measured data: ``../shared/data`` beside the repository, never a copy in it.

``METROSTAND_SHARED_DATA`` overrides the place. Otherwise the first ``shared/data`` folder beside the
repository root or one of its ancestors is used (a clone in ``X/repo`` finds ``X/shared/data``; a git
worktree one level deeper finds the same folder). Tests that need the data skip with the reason below
when it is absent.
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ENV = "METROSTAND_SHARED_DATA"


def shared_data() -> Path:
    """The shared data folder (it may not exist: callers check)."""
    if os.environ.get(ENV):
        return Path(os.environ[ENV])
    for parent in REPO.parents:
        if (parent / "shared" / "data").is_dir():
            return parent / "shared" / "data"
    return REPO.parent / "shared" / "data"


SKY = shared_data() / "sky"
SKY_FRAMES = sorted(SKY.glob("*.tiff"))
needs_sky_frames = pytest.mark.skipif(
    len(SKY_FRAMES) < 6,
    reason=f"the six real sky frames are not in {SKY} (put shared/data beside the repository or set {ENV})")
