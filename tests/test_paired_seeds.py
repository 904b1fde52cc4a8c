"""scripts/paired_seeds.py pairs one variant of each source, never a mix of them."""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

import pytest

_SPEC = importlib.util.spec_from_file_location(
    "paired_seeds", Path(__file__).resolve().parents[1] / "scripts" / "paired_seeds.py"
)
paired = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(paired)


def _csv(path: Path, rows: list[tuple[int, bool, int, str]], method: str = "gpis") -> Path:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["key", "task", "method", "seed", "status", "success", "steps", "overrides"])
        for seed, ok, steps, ov in rows:
            w.writerow([f"peg-t/{method}/{seed}/{ov}", "peg-t", method, seed, "ok", ok, steps, ov])
    return path


def test_each_source_gives_the_rows_of_its_variant(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    # one file with two variants of the same seeds: the default and gpis.zeta=0.9
    src = _csv(tmp_path / "t.csv", [(s, True, 100 + s, "[]") for s in range(3)]
               + [(s, s != 1, 200 + s, '["gpis.zeta=0.9"]') for s in range(3)])
    assert paired.main([str(src), str(src), "--task", "peg-t", "--method", "gpis",
                        "--variant-b", "gpis.zeta=0.9"]) == 0
    out = capsys.readouterr().out
    assert "| 0 | success in 100 | success in 200 |" in out
    assert "| 1 | success in 101 | failure in 201 |" in out
    assert "success: A 3/3, B 2/3" in out and "B - A +100.0" in out
    assert "only A 1, only B 0: McNemar exact p = 1" in out  # one discordant seed proves nothing


def test_an_unknown_variant_names_the_ones_there(tmp_path: Path) -> None:
    src = _csv(tmp_path / "t.csv", [(0, True, 100, "[]")])
    with pytest.raises(SystemExit, match=r"variants there: \[''\]"):
        paired.main([str(src), str(src), "--task", "peg-t", "--method", "gpis", "--variant-a", "x"])


def test_two_methods_on_the_same_seeds(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    a = _csv(tmp_path / "a.csv", [(s, True, 100 + s, "[]") for s in range(3)])
    b = _csv(tmp_path / "b.csv", [(s, s != 2, 150 + s, "[]") for s in range(3)], method="tampc")
    assert paired.main([str(a), str(b), "--task", "peg-t", "--method", "gpis", "--method-b", "tampc"]) == 0
    out = capsys.readouterr().out
    assert "gpis (A) against tampc (B)" in out and "| 2 | success in 102 | failure in 152 |" in out
    assert "success: A 3/3, B 2/3" in out and "B - A +50.0" in out


def test_no_seed_where_both_succeed_is_said(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    a = _csv(tmp_path / "a.csv", [(s, True, 100 + s, "[]") for s in range(3)])
    b = _csv(tmp_path / "b.csv", [(s, False, 500, "[]") for s in range(3)], method="tampc")
    assert paired.main([str(a), str(b), "--task", "peg-t", "--method", "gpis", "--method-b", "tampc"]) == 0
    out = capsys.readouterr().out
    assert "no seed where both succeed" in out and "nan" not in out
    assert "only A 3, only B 0: McNemar exact p = 0.25" in out


def test_a_side_of_several_sweeps_pools_their_seeds(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    # a condition run as two sweeps (seeds 0-1 and 2-3) against one sweep of all four
    a1 = _csv(tmp_path / "a1.csv", [(s, True, 100 + s, "[]") for s in range(2)])
    a2 = _csv(tmp_path / "a2.csv", [(s, True, 100 + s, "[]") for s in range(2, 4)])
    b = _csv(tmp_path / "b.csv", [(s, s < 1, 150 + s, "[]") for s in range(4)])
    assert paired.main([f"{a1},{a2}", str(b), "--task", "peg-t", "--method", "gpis"]) == 0
    out = capsys.readouterr().out
    assert "4 common seeds" in out and "| 3 | success in 103 | failure in 153 |" in out
    assert "only A 3, only B 0: McNemar exact p = 0.25" in out
    with pytest.raises(SystemExit, match="no such results folder"):
        paired.main([f"{a1},{tmp_path / 'missing'}", str(b), "--task", "peg-t", "--method", "gpis"])
