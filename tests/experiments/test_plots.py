"""Summary comparison figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from online_gpis.experiments.plots import plot_comparison
from online_gpis.experiments.table import make_table


def _rows() -> list[dict]:
    rows = []
    for task in ("peg-u", "rope"):
        for method, p in (("gpis", 0.9), ("tampc", 0.5), ("partial-sdf", 0.0)):
            for seed in range(6):
                ok = seed < round(p * 6)
                rows.append({"task": task, "method": method, "seed": seed, "status": "ok",
                             "success": ok, "steps": 100 + 7 * seed if ok else 500})
    rows.append({"task": "rope", "method": "gpis", "seed": 9, "status": "error",
                 "success": None, "steps": None})
    return rows


@pytest.mark.parametrize("suffix", [".png", ".pdf"])
def test_plot_written(tmp_path: Path, suffix: str) -> None:
    path = plot_comparison(_rows(), tmp_path / "figs" / f"table1{suffix}")
    assert path.is_file() and path.stat().st_size > 1000
    if suffix == ".png":
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_accepts_aggregated_table(tmp_path: Path) -> None:
    path = plot_comparison(make_table(_rows()), tmp_path / "t.png")
    assert path.stat().st_size > 1000
    with pytest.raises(ValueError):
        plot_comparison([], tmp_path / "empty.png")


def test_step_error_bars_never_reach_below_zero():
    from online_gpis.experiments.plots import _steps_series

    entries = [{"m": 60.0, "ci": 150.0}, {"m": 200.0, "ci": 30.0}, {"m": None, "ci": None}]
    mid, err = _steps_series(entries, "m", "ci")
    assert err.shape == (2, 3)
    np.testing.assert_allclose(err[:, 0], [60.0, 150.0])  # lower side clipped at 0 steps
    np.testing.assert_allclose(err[:, 1], [30.0, 30.0])
    assert np.isnan(mid[2]) and (err[:, 2] == 0).all()
