"""scripts/peg_random_breakdown.py: success by the board's wall count and detour, from a trials.csv."""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

import pytest

from online_gpis.tasks.peg.random_layout import generate

_SPEC = importlib.util.spec_from_file_location(
    "peg_random_breakdown", Path(__file__).resolve().parents[1] / "scripts" / "peg_random_breakdown.py"
)
breakdown = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(breakdown)


def _csv(path: Path, rows: list[tuple[str, int, bool, int, str]]) -> Path:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["key", "task", "method", "seed", "status", "success", "steps", "overrides"])
        for task, seed, ok, steps, method in rows:
            w.writerow([f"{task}/{method}/{seed}", task, method, seed, "ok", ok, steps, "[]"])
    return path


def test_breakdown_counts_by_wall_count_and_pairs(tmp_path: Path) -> None:
    seeds = list(range(6))
    walls = {s: len(generate(s).layout.boxes) for s in seeds}
    rows = [("peg-random", s, True, 100 + s, "gpis") for s in seeds]
    rows += [("peg-random", s, s % 2 == 0, 300, "tampc") for s in seeds]
    rows += [("peg-t", 0, True, 50, "gpis")]  # another task: left out
    src = _csv(tmp_path / "trials.csv", rows)
    got = breakdown.trials([str(src)])
    assert len(got) == 12 and {r["walls"] for r in got} == set(walls.values())
    text = breakdown.tables(got)
    assert "6 boards, seeds 0-5" in text
    assert "| gpis | 6/6 (1.00" in text and "| tampc | 3/6 (0.50" in text
    for w in set(walls.values()):  # the per-wall-count cell of gpis counts that many boards
        n = sum(1 for s in seeds if walls[s] == w)
        assert f"{n}/{n} (1.00" in text.split("\n| gpis |")[1].split("\n")[0]
    # paired: gpis succeeds where tampc fails on the three odd seeds, never the other way
    paired = text.split("row succeeds, column fails")[1]
    assert "| gpis | - | 3 |" in paired and "| tampc | 0 | - |" in paired
    assert "- gpis against tampc: 3 against 0, p = 0.25" in paired  # 2 x (1/2)^3
    png = breakdown.figure(got, tmp_path / "b.png")
    assert png.stat().st_size > 0


def test_breakdown_refuses_sources_without_peg_random_trials(tmp_path: Path) -> None:
    src = _csv(tmp_path / "trials.csv", [("peg-t", 0, True, 50, "gpis")])
    with pytest.raises(SystemExit, match="no finished peg-random trials"):
        breakdown.main([str(src)])
