"""Summary comparison figure."""

from __future__ import annotations

from pathlib import Path

import pytest
from matplotlib.container import BarContainer
from matplotlib.figure import Figure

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


def test_step_error_bars_never_reach_below_zero(tmp_path: Path, monkeypatch) -> None:
    """The drawn steps error bars: the t-interval's half-width, the lower side clipped at zero
    steps; no bar where a method has no successful trial."""
    drawn: list[Figure] = []
    save = Figure.savefig

    def keep(fig, *args, **kwargs):
        drawn.append(fig)
        return save(fig, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", keep)
    none = dict.fromkeys(("paper_success", "paper_success_lo", "paper_success_hi",
                          "paper_steps_mean", "paper_steps_ci"))
    table = [{"task": "peg-u", "method": m, "variant": "", "success_rate": 0.5, "success_lo": 0.2,
              "success_hi": 0.8, "steps_mean": mean, "steps_ci": ci, **none}
             for m, mean, ci in (("gpis", 60.0, 150.0), ("tampc", 200.0, 30.0), ("mppi", None, None))]
    plot_comparison(table, tmp_path / "t.png")
    (steps,) = [ax for ax in drawn[0].axes if ax.get_ylabel().startswith("control steps")]
    (ours,) = [c.errorbar for c in steps.containers  # our bars, as the legend names them
               if isinstance(c, BarContainer) and c.get_label() == "this reproduction"]
    bars = [seg.tolist() for seg in ours.lines[2][0].get_segments()]
    assert [[y for _, y in seg] for seg in bars] == [[0.0, 210.0], [170.0, 230.0], []]


def test_a_task_with_more_rows_gets_a_wider_panel(tmp_path: Path, monkeypatch) -> None:
    drawn: list[Figure] = []
    save = Figure.savefig
    monkeypatch.setattr(Figure, "savefig", lambda fig, *a, **k: (drawn.append(fig), save(fig, *a, **k))[1])
    rows = _rows() + [  # four more rope rows: rope has 7, peg-u 3
        {"task": "rope", "method": m, "seed": 0, "status": "ok", "success": True, "steps": 100}
        for m in ("mppi", "gpis-no-uncertainty", "a", "b")]
    plot_comparison(rows, tmp_path / "t.png")
    peg, rope = (ax for ax in drawn[0].axes[:2])  # the success row: peg-u, then rope
    assert rope.get_position().width > 2 * peg.get_position().width
