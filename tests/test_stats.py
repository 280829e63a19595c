"""The Wilson interval against values computed by hand and its edge cases."""
import pytest

from sitl.experiments.stats import wilson


def test_wilson_matches_the_textbook_values():
    # computed by hand from the formula (and 50/100, 0/30 from the textbook tables)
    lo, hi = wilson(79, 80)
    assert lo == pytest.approx(0.93254, abs=1e-4) and hi == pytest.approx(0.99779, abs=1e-4)
    lo, hi = wilson(0, 30)
    assert lo == 0.0 and hi == pytest.approx(0.11351, abs=1e-4)
    lo, hi = wilson(50, 100)
    assert lo == pytest.approx(0.40383, abs=1e-4) and hi == pytest.approx(0.59617, abs=1e-4)


def test_wilson_edges():
    assert wilson(10, 10)[1] == 1.0 and wilson(10, 10)[0] < 1.0
    assert wilson(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError, match="k=5, n=3"):
        wilson(5, 3)

