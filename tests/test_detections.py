"""The Detections value type."""

import numpy as np
import pytest

from markerbench import Detections
from markerbench.detector import validate_detections


def test_singles_equal_one_by_one_construction():
    xy = np.array([[1.0, 2.0], [3.5, 4.25], [0.0, -1.0]], dtype=np.float32)
    score = np.array([0.9, 0.1, 0.5])
    fast = Detections.singles(xy, score)
    slow = [Detections(xy[i : i + 1], score[i : i + 1]) for i in range(3)]
    for a, b in zip(fast, slow):
        assert a.xy.dtype == np.float64 and a.xy.shape == (1, 2) and a.score.shape == (1,) and a.ids is None
        assert np.array_equal(a.xy, b.xy) and np.array_equal(a.score, b.score)
        validate_detections("fast", a)
    assert Detections.singles(np.zeros((0, 2)), np.zeros(0)) == []


def test_singles_refuses_mismatched_lengths():
    with pytest.raises(ValueError, match="3 points but 2 scores"):
        Detections.singles(np.zeros((3, 2)), np.zeros(2))
