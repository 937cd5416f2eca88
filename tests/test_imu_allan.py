"""Allan deviation (docs/imu.md "Allan deviation"): a bias instability B is reported only where the record resolves
it — not from white noise alone, nor from a record too short to leave the white noise (QA finding 13: "B 0.775 deg/h"
on a white-noise stand, "B 0.00127 m/s^2" from a 2 s record) — and N, B, K carry the Allan deviation's standard
uncertainty from the number of independent clusters."""
from __future__ import annotations

import numpy as np
import pytest

from metrostand.cli import main
from metrostand.plugins.imu.allan import allan_deviation, allan_report, noise_terms
from metrostand.plugins.imu.dataset import write_dataset
from metrostand.plugins.imu.simulate import Noise, design, simulate, true_parameters

TRUTH = true_parameters(np.random.default_rng(1))


def flicker(n: int, fs: float, b: float, rng: np.random.Generator) -> np.ndarray:
    """n samples at fs of bias-instability (flicker) noise of coefficient b: IEEE 952 C's two-sided PSD
    B²/(2π f), i.e. one-sided B²/(π f), shaped in the frequency domain (its Allan floor 0.664 b)."""
    f = np.fft.rfftfreq(n, 1.0 / fs)
    psd = np.zeros_like(f)
    psd[1:] = b**2 / (np.pi * f[1:])
    z = (rng.standard_normal(len(f)) + 1j * rng.standard_normal(len(f))) / np.sqrt(2.0)
    return np.fft.irfft(np.sqrt(psd * fs * n / 2.0) * z, n)


def test_white_noise_only_leaves_b_not_resolved_with_the_record_it_would_need():
    fs, acc, gyr = 50.0, 0.005, 2e-4
    ds = simulate(design("single", static_s=2000.0), TRUTH, fs=fs, noise=(Noise(acc), Noise(gyr)), seed=6)
    rep = allan_report(ds)
    for name, a in rep["axes"].items():
        assert a["B"] is None and a["B_sigma"] is None and not a["B_resolved"], (name, a["B_note"])
        assert a["B_upper"] > 0 and a["record_needed_s"] > rep["duration_s"] and "not resolved" in a["B_note"]
        white = (acc if name.startswith("acc") else gyr) / np.sqrt(fs)  # per √s
        assert 0 < a["si"]["N_sigma"] < 0.05 * a["si"]["N"]
        assert abs(a["si"]["N"] - white) < 3 * a["si"]["N_sigma"], name


def test_a_two_second_record_resolves_no_b(tmp_path, capsys):
    ds = simulate(design("single", static_s=2.0), TRUTH, fs=100.0, seed=2)
    path = write_dataset(ds, tmp_path / "ds")
    capsys.readouterr()
    assert main(["imu", "allan", str(path.parent), "--json", str(tmp_path / "a.json")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 6 and all(", B < " in line and "(not resolved)" in line for line in lines), lines
    assert all(" ± " in line.split(", B ")[0] for line in lines)  # N with its uncertainty


def test_bias_instability_is_resolved_within_its_uncertainty():
    """White noise plus a bias instability of known B: resolved, B within 2σ of the truth (measured over seeds 0–19:
    (B − B_true)/σ_B from −2.6 to +0.6, median −0.5; σ_B/B 8–22 %), N within 3σ."""
    fs, n, white, b = 10.0, 200_000, 1e-3, 1e-4
    rng = np.random.default_rng(0)
    x = white * rng.standard_normal(n) + flicker(n, fs, b, rng)
    taus, ad = allan_deviation(x, fs)
    t = noise_terms(taus, ad, n, fs)
    assert t["B_resolved"] and t["B_upper"] is None and t["record_needed_s"] is None
    assert 0 < t["B_sigma"] < 0.3 * t["B"]
    assert abs(t["B"] - b) < 2 * t["B_sigma"], (t["B"], t["B_sigma"])
    assert abs(t["N"] - white / np.sqrt(fs)) < 3 * t["N_sigma"]


@pytest.mark.parametrize("clusters", [3.0, 11.0, 101.0])
def test_sigma_follows_the_number_of_independent_clusters(clusters):
    """σ(σ_A)/σ_A = 1/√(2(M/m − 1)) (non-overlapping clusters) against the scatter of the overlapping Allan deviation
    at one τ over 200 independent white-noise records (the scatter of that estimate: 5 %): the formula is the
    conservative side, the overlapping estimator scatters 0.81–0.83 × as much (measured at 3, 11, 101 clusters)."""
    from metrostand.plugins.imu.allan import relative_uncertainty

    fs, m = 1.0, 8
    n = int(clusters * m)
    rng = np.random.default_rng(int(clusters))
    est = []
    for _ in range(200):
        taus, ad = allan_deviation(rng.standard_normal(n), fs)
        est.append(ad[list(taus).index(m)])
    rel = np.std(est, ddof=1) / np.mean(est)
    stated = float(relative_uncertainty(np.array([m]), n, fs)[0])
    assert 0.7 * stated < rel < 1.1 * stated, (rel, stated)
