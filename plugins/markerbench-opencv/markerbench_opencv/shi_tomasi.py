"""``shi-tomasi``: OpenCV's Shi-Tomasi (minimal eigenvalue) corners via goodFeaturesToTrackWithQuality."""

from __future__ import annotations

from ._gftt import GoodFeaturesDetector, gftt_options


class ShiTomasi(GoodFeaturesDetector):
    """The strongest Shi-Tomasi corner (min eigenvalue of the structure tensor), whole-pixel.

    Returns (x, y) float64 in OpenCV's = markerbench's convention (origin at the centre of
    the top-left pixel); score = the minimal eigenvalue OpenCV reports for the corner.
    """

    name = "shi-tomasi"
    paper_row = "Shi-Tomasi"
    paper_difference = ("Harris / Shi-Tomasi: the notebook discarded candidates farther than 4 px from the true "
                        "position (a ground-truth gate); here the top candidate counts wherever it is (a far-off one "
                        "is a false positive and a miss).")
    description = "OpenCV Shi-Tomasi corners (goodFeaturesToTrack), whole-pixel; score = min eigenvalue"
    modes = frozenset({"patch"})
    use_harris = False
    options = gftt_options()
