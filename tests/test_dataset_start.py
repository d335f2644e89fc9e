"""``iter_chunks(..., start=s)`` streams samples s.. of a split, byte-identical to a read from 0."""

import numpy as np
import pytest

import markerbench
from markerbench.errors import UsageError


@pytest.mark.parametrize("name", ["synthetic-easy", "synthetic-medium"])
@pytest.mark.parametrize("start,n,chunk", [(0, 7, 3), (5, 1200, 256), (999, 3, 2), (1000, 10, 10), (1503, 600, 1000)])
def test_start_offset_gives_the_same_bytes(name, start, n, chunk):
    ds = markerbench.get_dataset(name)
    full = list(ds.iter_chunks("train", start + n, 1000))
    images = np.concatenate([c.images for c in full])[start:]
    points = [p for c in full for p in c.points][start:]
    got = list(ds.iter_chunks("train", n, chunk, start=start))
    assert all(len(c) <= chunk for c in got)
    assert np.array_equal(np.concatenate([c.index for c in got]), np.arange(start, start + n))
    assert np.array_equal(np.concatenate([c.images for c in got]), images)
    gp = [p for c in got for p in c.points]
    assert len(gp) == len(points) and all(np.array_equal(a, b) for a, b in zip(gp, points))


def test_negative_start_is_a_usage_error():
    with pytest.raises(UsageError):
        markerbench.get_dataset("synthetic-easy").iter_chunks("train", 4, start=-1)
