"""What ``print`` shows of the analysis' results: a summary line, never the scanned arrays."""

from __future__ import annotations

import numpy as np

from nashseek.analysis.delay import DelayBound
from nashseek.analysis.sampling import SamplePeriodBound


def test_a_sample_period_bound_prints_one_line_without_its_arrays():
    grid = np.linspace(1e-3, 0.06, 60)
    bound = SamplePeriodBound(0.0428571, True, grid, 0.5 + grid, "exact: the game is affine")
    text = repr(bound)
    assert "\n" not in text and "[" not in text and "array" not in text, text
    assert "period=0.0428571" in text and "60 periods scanned" in text and "exact" in text
    assert bound.to_dict()["grid"] == grid.tolist()  # (the arrays are all still there)


def test_a_delay_bound_prints_one_line_without_its_arrays():
    bound = DelayBound(3, False, 0.01, np.linspace(0.2, 1.1, 60), "linearised at x*")
    text = repr(bound)
    assert "\n" not in text and "[" not in text and "array" not in text, text
    assert "delay=3" in text and "linearised" in text and "60 delays scanned" in text
