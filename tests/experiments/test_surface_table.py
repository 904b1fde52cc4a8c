"""``online-gpis table --surface``: a row per (task, method, variant), as Table I has."""

from online_gpis.experiments.surface import surface_table


def _trial(method: str, precision: float, variant: str = "") -> dict:
    region = {"precision": precision, "recall": 0.5, "recall_seen": 0.6, "recall_unseen": 0.1,
              "phantom_m3": 1e-3, "chamfer_m": 0.05}
    return {"task": "rope", "method": method, "variant": variant, "surface": {"region": "L", "L": region}}


def test_variants_are_rows_of_their_own():
    frame = _trial("gpis", 0.1, "gpis.visibility=frame")
    text = surface_table([_trial("gpis", 0.4), _trial("gpis", 0.6), frame])
    rows = [line for line in text.splitlines() if line.startswith("| rope")]
    assert len(rows) == 2
    assert rows[0].startswith("| rope | gpis | 2 | L | 0.50 [0.45, 0.55]")
    assert rows[1].startswith("| rope | gpis [gpis.visibility=frame] | 1 | L | 0.10 [0.10, 0.10]")
    assert "| 1000.00 [1000.00, 1000.00] |" in rows[1]  # phantom volume in cm^3


def test_trial_surfaces_keep_what_labels_a_row(tmp_path):
    import json

    from online_gpis.experiments.surface import trial_surfaces

    d = tmp_path / "rope" / "gpis" / "seed-000"
    d.mkdir(parents=True)
    summary = {"task": "rope", "method": "gpis", "seed": 0, "overrides": ["estimator=true"],
               "estimator": "true", "surface": _trial("gpis", 0.5)["surface"]}
    (d / "summary.json").write_text(json.dumps(summary))
    (t,) = trial_surfaces([tmp_path])
    assert t["estimator"] == "true" and t["overrides"] == ["estimator=true"] and t["dir"] == d
