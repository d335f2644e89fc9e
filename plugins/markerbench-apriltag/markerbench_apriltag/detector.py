"""AprilTag 3 tag corners (``apriltag``), frame mode, through apriltag-python (libapriltag 3.4.5).

Every corner of every decoded tag is a point with id ``tag_id * 4 + k``, k = 0..3 in the
order of markerbench-opencv's ``aruco`` detectors: the tag's own top-left, top-right,
bottom-right, bottom-left as ``cv2.aruco.generateImageMarker`` draws the same
DICT_APRILTAG_* marker, whatever the tag's rotation in the image. libapriltag returns
its corners as p[0..3] = its own tag frame's left-bottom, right-bottom, right-top,
left-top (apriltag-python's ``lb-rb-rt-lt``), and ``apriltag_to_image`` draws its tags
turned by 180 degrees from OpenCV's drawing, so OpenCV's corner k is p[(1, 0, 3, 2)[k]]
(checked on OpenCV-rendered tags against the ``aruco`` detector; the same permutation
real-apriltag's reference uses). The four corners of a tag share its score, AprilTag's
decision margin (the mean over the data bits of how far each bit's grey value sits from
its decision threshold; higher = more confident).

Coordinate convention: libapriltag puts the centre of the top-left pixel at (0.5, 0.5);
with edge refinement on its corners sit +0.50 px off markerbench's convention in x and y
(measured: scripts/apriltag_convention.py), so ``corner_offset`` (default 0.5) is
subtracted from every coordinate.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from markerbench import Detections, Detector, Option, UsageError

#: The families libapriltag 3.4 knows: name -> (number of codes, data bits).
FAMILIES: dict[str, tuple[int, int]] = {
    "tag16h5": (30, 16), "tag25h9": (35, 25), "tag36h10": (2320, 36), "tag36h11": (587, 36),
    "tagCircle21h7": (38, 21), "tagCircle49h12": (65535, 49), "tagCustom48h12": (42211, 48),
    "tagStandard41h12": (2115, 41), "tagStandard52h13": (48714, 52),
}
DEFAULT_FAMILY = "tag36h11"
_BY_LOWER = {n.lower(): n for n in FAMILIES}

#: OpenCV's corner k (marker TL, TR, BR, BL) = libapriltag's p[CORNER_ORDER[k]].
CORNER_ORDER = (1, 0, 3, 2)

#: libapriltag's quick-decode table: 3 slots of 16 bytes per code and correctable bit pattern,
#: allocated in one calloc whose entry count is a C int. Refused above this many bytes.
MAX_DECODE_TABLE_BYTES = 2 * 1024 ** 3


def family_name(value: Any) -> str:
    """Normalise a family name: case-insensitive, ``tag`` optional, OpenCV's ``DICT_APRILTAG_36h11`` accepted.

    An unknown name comes back unchanged (the option's ``choices`` then refuse it).
    """
    raw = str(value).strip()
    key = raw.lower()
    if key.startswith("dict_apriltag_"):
        key = "tag" + key[len("dict_apriltag_"):]
    elif not key.startswith("tag"):
        key = "tag" + key
    return _BY_LOWER.get(key, raw)


def decode_table_bytes(family: str, max_hamming: int) -> int:
    """Bytes libapriltag 3.4 allocates for ``family``'s quick-decode table at ``max_hamming`` (its formula)."""
    ncodes, n = FAMILIES[family]
    per_code = 1 + (n if max_hamming >= 1 else 0) + (n * (n - 1) if max_hamming >= 2 else 0) \
        + (n * (n - 1) * (n - 2) if max_hamming >= 3 else 0)
    return 3 * 16 * ncodes * per_code


class AprilTag(Detector):
    """AprilTag 3's tag corners as points with ids tag_id*4 + k; score = decision margin."""

    name = "apriltag"
    description = ("AprilTag 3 tag corners (libapriltag 3.4.5 via apriltag-python), ids tag_id*4+k in OpenCV's "
                   "aruco corner order; -0.5 px to markerbench's pixel-centre convention; score = decision margin")
    modes = frozenset({"frame"})
    target = "marker-corner"
    options: ClassVar[dict[str, Option]] = {
        "family": Option(
            DEFAULT_FAMILY, "tag family: " + ", ".join(FAMILIES) + " (case-insensitive; OpenCV's DICT_APRILTAG_36h11 "
            "etc. accepted, the same meaning as the aruco detectors' `dictionary`). Not searched: it names the tags "
            "in the scene", type=family_name, choices=tuple(FAMILIES), search=None),
        "quad_decimate": Option(
            2.0, "find quads on the image decimated by this factor (AprilTag default 2; 1 = full resolution, "
            "finds smaller tags); decoding and edge refinement use the full image",
            type=float, low=1.0, high=8.0, search=[1.0, 1.5, 2.0, 3.0]),
        "quad_sigma": Option(
            0.0, "Gaussian blur sigma for the quad search, px (AprilTag default 0; negative sharpens). With "
            "quad_decimate 1 libapriltag blurs the full image, so decoding and refinement see the blur too",
            type=float, low=-4.0, high=10.0, search=[0.0, 0.4, 0.8, 1.6]),
        "refine_edges": Option(
            True, "snap each quad edge to the strongest nearby gradient (AprilTag default on). Off, the corners "
            "carry a bias that corner_offset does not remove (see the README)",
            type=bool, search=[True, False]),
        "max_hamming": Option(
            2, "decode tags with up to this many bit errors (AprilTag's apriltag_detector_add_family default 2; "
            "apriltag-python's 1). The decode table grows fast: a family/max_hamming pair needing more than "
            "2 GiB is refused (tagCircle49h12, tagCustom48h12, tagStandard52h13 need <= 1)",
            type=int, low=0, high=3, search=[0, 1, 2]),
        "nthreads": Option(
            1, "libapriltag worker threads (speed only: the detections are the same for any count). "
            "Not searched: not an accuracy knob", type=int, low=1, high=64, search=None),
        "corner_offset": Option(
            0.5, "subtracted from every corner's x and y: libapriltag puts pixel centres at (0.5, 0.5); "
            "0 = the library's raw corners. Not searched: a coordinate convention, not a tuning knob",
            type=float, low=-2.0, high=2.0, search=None),
    }
    position_tolerance_px = 0.25  # refined corners: max 0.07 px on the contract scene, 0.10 on random poses

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        import apriltag  # apriltag-python

        cfg = self.config
        need = decode_table_bytes(cfg["family"], cfg["max_hamming"])
        if need > MAX_DECODE_TABLE_BYTES:
            raise UsageError(f"{self.name}: family={cfg['family']} with max_hamming={cfg['max_hamming']} needs a "
                             f"{need / 1024 ** 3:.1f} GiB decode table (limit {MAX_DECODE_TABLE_BYTES / 1024 ** 3:.0f} "
                             "GiB); use a smaller max_hamming")
        try:
            self._detector = apriltag.apriltag(cfg["family"], threads=cfg["nthreads"], maxhamming=cfg["max_hamming"],
                                               decimate=cfg["quad_decimate"], blur=cfg["quad_sigma"],
                                               refine_edges=cfg["refine_edges"])
        except (RuntimeError, ValueError, MemoryError) as exc:
            raise UsageError(f"{self.name}: libapriltag refused {cfg}: {exc}") from None
        # libapriltag reads past small images (segfaults below ~2*quad_decimate+1 rows, measured); no tag
        # fits in fewer than 8 px anyway
        self._min_side = max(8, math.ceil(4 * cfg["quad_decimate"]))
        self._offset = float(cfg["corner_offset"])

    def detect(self, image: np.ndarray) -> Detections:
        """Tag corners in one image.

        Args:
            image: (H, W) uint8 grey image; not modified.

        Returns:
            Detections with xy (4N, 2) float64 corners of N tags (sorted by tag id, then position),
            score (4N,) the tag's decision margin, ids (4N,) tag_id*4 + k.
        """
        arr = np.asarray(image)
        if arr.ndim != 2:
            raise ValueError(f"{self.name}: expected a 2-D grayscale image, got shape {arr.shape}")
        if arr.dtype != np.uint8:
            raise ValueError(f"{self.name}: expected a uint8 image, got dtype {arr.dtype}")
        if min(arr.shape) < self._min_side:
            return Detections.empty()
        # a private copy: libapriltag blurs the image it is given in place (quad_decimate 1, quad_sigma != 0)
        found = self._detector.detect(np.array(arr, dtype=np.uint8, order="C", copy=True))
        if not found:
            return Detections.empty()
        quads = np.array([d["lb-rb-rt-lt"] for d in found], np.float64).reshape(-1, 4, 2)[:, CORNER_ORDER]
        quads -= self._offset
        tag_ids = np.array([d["id"] for d in found], np.int64)
        margin = np.array([d["margin"] for d in found], np.float64)
        centre = quads.mean(axis=1)
        order = np.lexsort((centre[:, 1], centre[:, 0], tag_ids))  # by id, then position: any thread count
        quads, tag_ids, margin = quads[order], tag_ids[order], margin[order]
        ids = (tag_ids[:, None] * 4 + np.arange(4)[None, :]).reshape(-1)
        return Detections(quads.reshape(-1, 2), np.repeat(margin, 4), ids)

    def contract_scene(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Six tags of this detector's family at known sub-pixel poses in a 320x240 frame.

        Returns the (240, 320) uint8 image, the (24, 2) true corners and their (24,) ids
        tag_id*4 + k. Tags are ~84 px across (36h11: ~8.4 px per cell), turned by 0, 90,
        180, 270 and +-8 degrees, with a mild perspective.
        """
        from ._render import family_layout, render_tags, square_quads, tag_image

        family = self.config["family"]
        layout = family_layout(family)
        tag_ids = np.unique(np.linspace(0, layout.ncodes - 1, 6).round().astype(np.int64))
        centres = np.array([[58.3, 62.6], [160.4, 61.2], [262.1, 63.7], [57.6, 178.2], [161.2, 177.45],
                            [261.7, 178.9]])[: len(tag_ids)]
        angles = np.array([0.0, 90.0, 180.0, 270.0, 8.0, -8.0])[: len(tag_ids)]
        side = 84.0 * layout.width_at_border / layout.total_width  # the border square of an 84 px tag
        quads = square_quads(centres, side, angles, jitter=1.5, seed=3)
        image = render_tags([tag_image(family, int(i)) for i in tag_ids], layout.width_at_border, quads,
                            (240, 320))
        ids = (tag_ids[:, None] * 4 + np.arange(4)[None, :]).reshape(-1)
        return image, quads.reshape(-1, 2), ids
