"""``metrostand diagnose`` on a simulated data set file: valid multifov-diagnosis/1 JSON and a report."""
from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest

from metrostand.cli import main
from metrostand.plugins.diagnosis.diagnose import registry_effects
from metrostand.schemas import __file__ as schemas_init


def test_diagnose_command_writes_schema_valid_json_and_report(tmp_path: Path) -> None:
    assert main(["simulate", str(tmp_path / "ds"), "--step", "0.8", "--frames", "5", "--seed", "4",
                 "--effect", "centroid_pixel_phase:amp_u=0.02,amp_v=-0.015"]) == 0
    out = tmp_path / "out.json"
    assert main(["diagnose", str(tmp_path / "ds" / "dataset.yaml"), "--json", str(out), "--report", str(tmp_path / "rep")]) == 0
    doc = json.loads(out.read_text())
    schema = json.loads((Path(schemas_init).parent / "multifov-diagnosis-1.schema.json").read_text())
    jsonschema.validate(doc, schema)
    assert [c["effect"] for c in doc["causes"]] == ["centroid_pixel_phase"]
    assert doc["chi2_test"]["sigma_source"] == "descriptor"
    for name in ("diagnosis.md", "residual_vectors.png", "periodogram.png", "residual_vs_variables.png"):
        assert (tmp_path / "rep" / name).stat().st_size > 0
    # names with values and units, no Python dicts; the outliers candidate is the robust fit it is (QA finding 13)
    md = (tmp_path / "rep" / "diagnosis.md").read_text()
    assert "{" not in md and "seed" not in md
    assert "| outliers | robust fit (soft_l1 loss) |" in md
    unobservable = [o for o in doc["observability"] if o["unobservable"] or o["partly_unobservable"]]
    assert unobservable
    for o in unobservable:
        eff = registry_effects()[o["effect"]]
        unit = {p.name: p.unit for p in eff.global_params + eff.fov_params}
        assert ", ".join(f"{k} = {v:.3g} {unit[k]}" for k, v in o["stated"].items()) in md


@pytest.mark.parametrize("alpha", ["2", "0", "-0.1", "often"])
def test_alpha_outside_zero_one_is_refused_with_its_reason(alpha: str, capsys) -> None:
    with pytest.raises(SystemExit) as err:
        main(["diagnose", "any.yaml", "--alpha", alpha])
    assert err.value.code == 2
    assert "argument --alpha: the significance level must be" in capsys.readouterr().err
