"""The small-sample medians give np.median's value to the last bit (their whole point)."""

import numpy as np
import pytest

from services.common.smallstats import column_medians, median


def test_hand_checked_values():
    assert median([3.0]) == 3.0
    assert median([5, 1, 3]) == 3.0
    assert median([4, 1, 3, 2]) == 2.5
    assert median(np.array([[1, 9], [7, 3]])) == 5.0  # any shape: all its values
    assert column_medians([[0.0, 10.0], [2.0, 30.0], [1.0, 20.0]]).tolist() == [1.0, 20.0]


def test_no_values_is_an_error():
    with pytest.raises(ValueError, match="no values"):
        median([])


def test_equal_to_numpy_bit_for_bit_on_random_samples():
    rng = np.random.default_rng(5)
    for _ in range(20000):
        n = int(rng.integers(1, 24))
        x = rng.normal(0.0, 10.0 ** rng.uniform(-4, 4), n)
        if rng.random() < 0.3:
            x = np.round(x, 1)  # ties, as pixel areas and rows have
        assert median(x) == np.median(x)
        if rng.random() < 0.3:
            x = rng.integers(0, 400, n)  # integer areas
            assert median(x) == np.median(x)
    for _ in range(2000):
        points = rng.normal(0.0, 100.0, (int(rng.integers(1, 17)), 2))
        assert np.array_equal(column_medians(points), np.median(points, axis=0))
