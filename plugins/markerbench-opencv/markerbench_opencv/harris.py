"""``harris``: OpenCV's Harris corner detector through cv2.goodFeaturesToTrackWithQuality."""

from __future__ import annotations

from markerbench import Option

from ._gftt import GoodFeaturesDetector, gftt_options


class Harris(GoodFeaturesDetector):
    """The strongest Harris corner (det M - k tr(M)^2) at whole-pixel precision.

    Returns (x, y) float64 in OpenCV's = markerbench's convention (origin at the centre of
    the top-left pixel); score = the Harris response OpenCV reports for the corner.
    """

    name = "harris"
    paper_row = "Harris"
    paper_difference = ("Harris / Shi-Tomasi: the notebook discarded candidates farther than 4 px from the true "
                        "position (a ground-truth gate); here the top candidate counts wherever it is (a far-off one "
                        "is a false positive and a miss).")
    description = "OpenCV Harris corners (goodFeaturesToTrack, useHarrisDetector), whole-pixel; score = Harris response"
    modes = frozenset({"patch"})
    use_harris = True
    options = {
        **gftt_options(),
        "k": Option(
            0.04, "Harris free parameter k (OpenCV default, as in the notebook)",
            type=float, low=0.0, high=0.25, search=[0.02, 0.04, 0.06, 0.1],
        ),
    }
