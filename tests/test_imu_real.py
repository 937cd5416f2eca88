"""The real Ferraris session (../shared/data/imu): import in both of imucal's layouts and in raw counts,
calibrate, and agree with imucal's Ferraris result within 0.5 % of g (statics) and 1° (turns)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from metrostand.cli import main
from metrostand.plugins.imu.calibrate import fit_dataset
from metrostand.plugins.imu.dataset import read_dataset
from metrostand.plugins.imu.model import BASE_NAMES

from shared_data import ENV, shared_data

IMU = shared_data() / "imu"
SESSION, SECTIONS = IMU / "example_ferraris_session.csv", IMU / "example_ferraris_session_list.json"
pytestmark = pytest.mark.skipif(not SESSION.is_file(), reason=f"the real IMU session is not in {IMU} (set {ENV})")
RATE = "102.4"


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    out = tmp_path_factory.mktemp("real")
    assert main(["imu", "import", str(SESSION), "--sections", str(SECTIONS), "--sample-rate-hz", RATE,
                 "--out", str(out / "ds")]) == 0
    return read_dataset(out / "ds"), out


def test_agrees_with_imucal_and_every_parameter_has_a_sigma(imported, capsys):
    pytest.importorskip("imucal")
    from metrostand.plugins.imu.ferraris import imucal_in_spec_terms, imucal_info, sections

    ds, out = imported
    capsys.readouterr()
    # written, but suspect: the hand-held faces are not the nominal axes (acc χ²/dof 1430 against the statics' scatter)
    assert main(["calibrate", str(out / "ds"), "--json", str(out / "cal.json")]) == 3
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("metrostand calibrate: SUSPECT RESULT: acc χ²/dof 1430 outside its 99.9 % band") and "gyr χ²/dof" in first
    doc = json.loads((out / "cal.json").read_text())
    for k in BASE_NAMES:
        s = doc["parameters"][k]["sigma"]
        assert np.isfinite(s) and s > 0, k
    p = np.array([doc["parameters"][k]["value"] for k in BASE_NAMES])
    info = imucal_info(ds)
    g = 9.81
    for row in sections(ds, p, info):
        if row["kind"] == "static":
            assert abs(row["metrostand"] - row["imucal"]) < 0.005 * g, row
        else:
            assert abs(row["metrostand"] - row["imucal"]) < 1.0, row
            assert abs(abs(row["metrostand"]) - 360.0) < 1.0
    ref = imucal_in_spec_terms(info)
    for k in ("acc.s_x", "acc.s_y", "acc.s_z", "gyr.s_x", "gyr.s_y", "gyr.s_z"):
        assert abs(doc["parameters"][k]["value"] - ref[k]) < 1e-3, k


def test_part_column_layout_and_raw_counts_give_the_same_calibration(imported, tmp_path):
    ds, out = imported
    sections = json.loads(SECTIONS.read_text())
    lines = SESSION.read_text().splitlines()
    head = lines[0].split(",")
    part = [""] * (len(lines) - 1)
    for name, r in sections.items():
        for i in range(r["start"], r["end"]):
            part[i] = name
    (tmp_path / "part.csv").write_text("\n".join([lines[0] + ",part"] + [f"{l},{p}" for l, p in zip(lines[1:], part)]) + "\n")
    assert main(["imu", "import", str(tmp_path / "part.csv"), "--sample-rate-hz", RATE, "--out", str(tmp_path / "a")]) == 0
    a = fit_dataset(read_dataset(tmp_path / "a"))
    base = fit_dataset(ds)
    np.testing.assert_allclose(a.p, base.p, rtol=1e-9, atol=1e-12)
    # raw counts: 16-bit-like scales, integer outputs; the nominal scales come from the data
    scale = {"acc": 2048 / 9.81, "gyr": 16.4}
    rows = [lines[0]]
    for l in lines[1:]:
        c = l.split(",")
        v = [str(round(float(c[head.index(k)]) * scale[k[:3]])) if k != "n_samples" else c[0] for k in head]
        rows.append(",".join(v))
    (tmp_path / "counts.csv").write_text("\n".join(rows) + "\n")
    assert main(["imu", "import", str(tmp_path / "counts.csv"), "--sections", str(SECTIONS), "--sample-rate-hz", RATE,
                 "--units", "counts", "--out", str(tmp_path / "c")]) == 0
    c = read_dataset(tmp_path / "c")
    assert c.nominal_scales[0] == pytest.approx(scale["acc"], rel=0.03)
    assert c.nominal_scales[1] == pytest.approx(scale["gyr"] * np.rad2deg(1), rel=0.03)  # counts per rad/s
    fc = fit_dataset(c)
    from metrostand.plugins.imu.calibrate import segment_metrics

    for m_si, m_c in zip(segment_metrics(ds, base.p), segment_metrics(c, fc.p)):
        if m_si["kind"] == "static":
            assert m_c["specific_force_mps2"] == pytest.approx(m_si["specific_force_mps2"], abs=0.01)


def test_missing_section_is_one_line(tmp_path, capsys):
    bad = tmp_path / "s.json"
    d = json.loads(SECTIONS.read_text())
    del d["y_rot"]
    bad.write_text(json.dumps(d))
    assert main(["imu", "import", str(SESSION), "--sections", str(bad), "--sample-rate-hz", RATE, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "y_rot" in err[0] and str(bad) in err[0]


def test_diagnosis_of_the_session(imported, tmp_path, capsys):
    ds, out = imported
    capsys.readouterr()
    assert main(["diagnose", str(out / "ds"), "--json", str(tmp_path / "d.json")]) == 0
    d = json.loads((tmp_path / "d.json").read_text())
    # what needs a turntable is "not applicable" in the JSON, docs/imu.md and the one-line output alike (QA finding 14)
    assert d["not_applicable"] == ["earth_rate", "lever_arm", "time_offset"]
    assert not set(d["not_applicable"]) & set(d["unobservable"])
    assert capsys.readouterr().out == (f"causes: g_sensitivity; unobservable: {', '.join(d['unobservable'])}; "
                                       f"not applicable: earth_rate, lever_arm, time_offset -> {tmp_path / 'd.json'}\n")
    assert d["chi2_test"]["per_triad"]["acc"]["chi2"] / d["chi2_test"]["per_triad"]["acc"]["dof"] > 100  # hand-held faces
    rows = {r["effect"]: r for r in d["candidates"] if r["step"] == 1}
    assert rows["segment_orientation"]["status"].startswith("undetermined")
    assert rows["earth_rate"]["status"].startswith("not applicable")
    assert rows["g_sensitivity"]["status"] == "fitted" and rows["g_sensitivity"]["dof"] == 9
    # g-sensitivity (imucal's K_ga) is named at α = 0.01: the Bonferroni family is the two candidates tested
    # (g-sensitivity, outliers), not all seven (docs/imu.md: adjusted p = 0.008; over seven it was 0.028, not named)
    tested = [r for r in rows.values() if r["status"] == "fitted"]
    assert sorted(r["effect"] for r in tested) == ["g_sensitivity", "outliers"]
    g = rows["g_sensitivity"]
    assert g["p_adjusted"] == pytest.approx(2 * 10 ** g["log10_p"], rel=1e-9) and 0.001 < g["p_adjusted"] < 0.01
    assert [c["effect"] for c in d["causes"]] == ["g_sensitivity"] and g["verdict"] == "selected"


def test_g_sensitivity_fitted_on_top_agrees_with_imucal(imported):
    """Where imucal's model and the spec's differ: the gyro g-sensitivity imucal fits (K_ga = D_gyr G), fitted
    on top of the base model, gives imucal's values, each within 0.5σ (measured: 0.13σ at most)."""
    pytest.importorskip("imucal")
    from metrostand.plugins.imu.effects import EFFECTS
    from metrostand.plugins.imu.ferraris import imucal_in_spec_terms, imucal_info

    ds, _ = imported
    res = fit_dataset(ds, [EFFECTS["g_sensitivity"]()])
    ref = imucal_in_spec_terms(imucal_info(ds))
    for key in [k for k in ref if k.startswith("gyr.g_")]:
        i = res.keys.index(f"g_sensitivity.{key}")
        assert abs(res.p[i] - ref[key]) < 0.5 * res.sigma[i], (key, res.p[i], ref[key], res.sigma[i])
