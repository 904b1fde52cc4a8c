"""experiments/stats.py: McNemar's exact test (Wilson and t intervals: tests/experiments/test_table.py)."""

from __future__ import annotations

import pytest

from online_gpis.experiments.stats import mcnemar_p


def test_mcnemar_p_is_the_exact_two_sided_binomial() -> None:
    assert mcnemar_p(0, 0) == 1.0
    assert mcnemar_p(7, 0) == pytest.approx(2 / 2**7)  # the rope ablation's 7 discordant seeds
    assert mcnemar_p(0, 7) == mcnemar_p(7, 0)
    assert mcnemar_p(18, 7) == pytest.approx(2 * 726206 / 2**25)  # 2 P(X <= 7), X ~ B(25, 1/2)
    assert mcnemar_p(9, 8) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="discordant counts"):
        mcnemar_p(-1, 2)
