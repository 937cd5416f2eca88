"""FOV stations: at (outer, middle, inner) = (-pitch, 0, -yaw) a zenith star is on the FOV's boresight (multi-FOV model)."""
from __future__ import annotations

import numpy as np
import pytest

from metrostand.plugins.multifov.steps import fov_station

model = pytest.importorskip("metrostand.plugins.multifov.model")


@pytest.mark.parametrize("yaw, pitch", [(0, -30), (120, -30), (240, -30), (0, -50), (180, -50), (37, -12)])
def test_zenith_star_is_on_the_boresight_at_the_station(yaw, pitch):
    geo = model.Geometry(pixel_pitch_mm=0.0055, image_size_px=(2048, 2048), fov_ids=(1,))
    m = model.MultiFovModel(geo)
    fov = {"yaw": np.radians(yaw), "pitch": np.radians(pitch), "roll": 0.0, "f": 64.4, "x0": 1024.0, "y0": 1024.0}
    p = m.vector(alpha=0.0, beta=np.pi / 2, fovs={1: fov})
    st = fov_station({"yaw_deg": yaw, "pitch_deg": pitch})
    obs = model.Observations(fov=[1], angles_deg=[[st["outer"], st["middle"], st["inner"]]], t_s=[0.0])
    uv, _ = m.predict(p, obs)
    assert uv[0] == pytest.approx([1024.0, 1024.0], abs=1e-6)
