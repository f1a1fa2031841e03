"""Where a calibrated model fails, in numbers: the rank correlation the words are built on."""

import numpy as np
from hypothesis import given, strategies as st

from cannula_cli.analysis.residuals import spearman


@given(st.lists(st.tuples(st.integers(-5, 5), st.floats(-1e3, 1e3, allow_nan=False)), min_size=3, max_size=40))
def test_spearman_is_scipys_with_ties(pairs):
    """Against scipy.stats.spearmanr (the reference), on values with many ties (small integers)."""
    from scipy import stats

    x, y = np.array(pairs, dtype=float).T
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return
    assert np.isclose(spearman(x, y), stats.spearmanr(x, y).statistic, rtol=0, atol=1e-12)


def test_spearman_of_a_monotone_trend_is_one_whatever_its_shape():
    x = np.linspace(0.0, 3.0, 20)
    assert spearman(x, np.exp(x)) == 1.0 and spearman(x, -x**3) == -1.0
