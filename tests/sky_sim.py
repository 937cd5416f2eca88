"""Simulated sky frames with a known truth: the camera of the real frames with a pixel-phase S-curve, stars
spread over the 11° field, centroids with the stated σ of faint and bright stars (tests of issue 15)."""
from __future__ import annotations

from typing import Sequence

import numpy as np

from metrostand.plugins.sky.calibrate import SkyCamera
from metrostand.plugins.sky.identify import FrameMatches

AMP = (-0.07, -0.055)  # px, the S-curve of the real frames' PSF fit (docs/sky.md)
TRUE = {"f": 35.29, "x0": 514.0, "y0": 382.0, "q1": 9e-5, "q2": 0.0, "p1": 0.0, "p2": 0.0,
        "centroid_pixel_phase.amp_u": AMP[0], "centroid_pixel_phase.amp_v": AMP[1]}


def camera(with_phase: bool) -> SkyCamera:
    from metrostand.plugins.diagnosis.diagnose import registry_effects

    return SkyCamera(0.0069, (1024, 768), [registry_effects()["centroid_pixel_phase"]()] if with_phase else [])


def frames(rng: np.random.Generator, n_frames: int = 5, stars: int = 300, focal_change: Sequence[float] | None = None
           ) -> list[FrameMatches]:
    """Frames at random attitudes; centroids = the true camera (S-curve included) + noise of σ 0.05–0.2 px.
    ``focal_change``: per frame, a relative change of the focal length in that frame only (a plate scale
    that no catalogue effect has)."""
    from metrostand.plugins.multifov.rotations import rot

    cam = camera(True)
    values = np.array([TRUE[n] for n in cam.names])
    out = []
    for k in range(n_frames):
        axis = rng.normal(size=3)
        a = rot(axis / np.linalg.norm(axis), rng.uniform(0, 2 * np.pi))
        uv = rng.uniform([10, 10], [1014, 758], (stars, 2))
        s = cam.backproject(values[:7], uv) @ a  # directions whose optics-only image is uv
        sigma = np.exp(rng.uniform(np.log(0.05), np.log(0.2), stars))
        here = values.copy()
        if focal_change is not None:
            here[0] *= 1.0 + focal_change[k]
        meas = cam.project(here, s @ a.T)[0] + rng.normal(0, 1, (stars, 2)) * sigma[:, None]
        out.append(FrameMatches(f"sim{k}", None, "ok", u=meas[:, 0], v=meas[:, 1], sigma=sigma, s=s,
                                source=np.arange(stars), star=np.arange(stars), mag=np.zeros(stars), ids=np.arange(stars)))
    return out
