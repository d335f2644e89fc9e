"""The Detections value type."""

import numpy as np
import pytest

from markerbench import Detections
from markerbench.detector import Detector, InvalidDetections, validate_detections
from markerbench.errors import DetectorError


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


# -- strict shapes and kinds -------------------------------------------------------------------

def _bypass(xy, score, ids=None) -> Detections:
    """A Detections whose fields never went through __post_init__ (what a hostile plugin can make)."""
    d = object.__new__(Detections)
    object.__setattr__(d, "xy", xy)
    object.__setattr__(d, "score", score)
    object.__setattr__(d, "ids", ids)
    return d


BAD = {
    "transposed": ((np.zeros((2, 5)), np.zeros(5), None), "shape (2, 5); expected (N, 2)"),
    "two-by-three": ((np.zeros((2, 3)), np.zeros(3), None), "looks transposed"),
    "flat": ((np.arange(6.0), np.zeros(3), None), "shape (6,)"),
    "three-d": ((np.zeros((3, 1, 2)), np.zeros(3), None), "shape (3, 1, 2)"),
    "complex": ((np.ones((1, 2)) * 1j, np.zeros(1), None), "complex128 (complex numbers)"),
    "strings": (([["1", "2"]], [1.0], None), "(strings)"),
    "objects": ((np.array([[1, 2]], dtype=object), [1.0], None), "(Python objects, not numbers)"),
    "booleans": ((np.ones((1, 2), bool), [1.0], None), "(booleans)"),
    "ragged": (([[1.0, 2.0], [3.0]], [1.0, 2.0], None), "could not be read as an array"),
    "score-short": ((np.zeros((3, 2)), np.zeros(2), None), "score has shape (2,) for 3 points"),
    "score-column": ((np.zeros((3, 2)), np.zeros((3, 1)), None), "score has shape (3, 1)"),
    "score-complex": ((np.zeros((1, 2)), np.ones(1) * 1j, None), "score has dtype complex128"),
    "ids-short": ((np.zeros((3, 2)), np.zeros(3), [1, 2]), "ids has shape (2,) for 3 points"),
    "ids-fraction": ((np.zeros((2, 2)), np.zeros(2), [1.0, 2.5]), "ids[1] = 2.5"),
    "ids-nan": ((np.zeros((1, 2)), np.zeros(1), [float("nan")]), "non-integer"),
    "ids-bool": ((np.zeros((1, 2)), np.zeros(1), [True]), "ids have dtype bool"),
    "ids-huge": ((np.zeros((1, 2)), np.zeros(1), np.array([2**63], dtype=np.uint64)), "64-bit"),
    "empty-wrong": ((np.zeros((0, 3)), np.zeros(0), None), "an empty result is (0, 2) or (0,)"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_construction_refuses_what_cannot_be_n_by_2_real_points(case):
    args, text = BAD[case]
    with pytest.raises(InvalidDetections) as exc:
        Detections(*args)
    assert text in str(exc.value)
    assert isinstance(exc.value, DetectorError) and isinstance(exc.value, ValueError)


@pytest.mark.parametrize("case", sorted(BAD))
def test_validation_names_the_detector_even_when_construction_was_skipped(case):
    (xy, score, ids), text = BAD[case]
    with pytest.raises(DetectorError, match=r"^sneaky returned invalid Detections: ") as exc:
        validate_detections("sneaky", _bypass(xy, score, ids))
    assert text in str(exc.value)


@pytest.mark.parametrize("xy, score, text", [
    ([[np.nan, 1.0]], [1.0], "non-finite coordinates (point 0 is (nan, 1.0))"),
    ([[1.0, 2.0], [np.inf, 1.0]], [1.0, 1.0], "point 1"),
    ([[1.0, 2.0]], [np.nan], "non-finite scores (score 0 is nan)"),
    ([[1.0, 2.0]], [-np.inf], "non-finite scores"),
])
def test_validation_refuses_non_finite_values(xy, score, text):
    with pytest.raises(DetectorError) as exc:
        validate_detections("nan-maker", Detections(np.array(xy), np.array(score)))
    assert str(exc.value).startswith("nan-maker returned ") and text in str(exc.value)


def test_good_results_pass_and_are_normalised():
    assert len(Detections.empty()) == 0 and Detections.empty().xy.shape == (0, 2)
    assert len(Detections([], [])) == 0 and Detections([], []).xy.shape == (0, 2)  # empty lists are fine
    one = Detections.single(1, 2, 3)
    assert one.xy.tolist() == [[1.0, 2.0]] and one.score.tolist() == [3.0]
    d = Detections(np.array([[1, 2], [3, 4]], dtype=np.int32), [0.5, True], np.array([4.0, 5.0]))
    assert d.xy.dtype == np.float64 and d.score.dtype == np.float64 and d.ids.dtype == np.int64
    assert d.ids.tolist() == [4, 5]
    assert validate_detections("fine", d) is d  # nothing to convert: the same object
    assert validate_detections("fine", one.top()) is one
    fixed = validate_detections("fine", _bypass([[1, 2]], [1], None))  # plain lists from a bypass: converted
    assert fixed.xy.dtype == np.float64 and fixed.xy.shape == (1, 2)
    with pytest.raises(DetectorError, match="returned list, expected Detections"):
        validate_detections("lister", [])


def test_singles_refuses_a_transposed_batch():
    with pytest.raises(InvalidDetections, match="looks transposed"):
        Detections.singles(np.zeros((2, 3)), np.zeros(3))
    with pytest.raises(InvalidDetections, match="complex"):
        Detections.singles(np.zeros((3, 2)) + 0j, np.zeros(3))


class Transposed(Detector):
    name = "transposed"
    modes = frozenset({"patch"})

    def detect(self, image):
        return Detections(np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]), np.ones(3))


class ComplexOut(Detector):
    name = "complex-out"
    modes = frozenset({"patch"})

    def detect(self, image):
        return Detections(np.array([[1.0 + 2j, 3.0]]), np.ones(1))


def test_the_runner_turns_invalid_detections_into_failed_rows():
    import fake_plugins

    import markerbench
    from markerbench.plugins import build_registry

    reg = build_registry(extra_plugins=[fake_plugins.GoodPlugin()], load_entrypoints=False)
    res = markerbench.run(detectors=[Transposed(), ComplexOut(), reg.build_detector("brightest-pixel")],
                          dataset="dots", n=16, tune_n=16, fps=False, registry=reg, progress=False, bootstrap=0)
    rows = {r["detector"]: r for r in res.rows}
    assert rows["transposed"]["status"] == "failed" and "looks transposed" in rows["transposed"]["error"]
    assert rows["complex-out"]["status"] == "failed" and "complex" in rows["complex-out"]["error"]
    assert rows["brightest-pixel"]["status"] == "ok"
