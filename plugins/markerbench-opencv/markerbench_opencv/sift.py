"""``sift``: OpenCV SIFT keypoints matched against rendered Secchi-disk templates.

SIFT's difference-of-Gaussians keypoints do not sit on an X-corner's centre (the Laplacian
of a symmetric X-corner vanishes there) but on its four sectors, which is why the paper's
SIFT row is off by ~2.7 px: the notebook averaged the keypoint positions. Here every
keypoint is matched to the nearest descriptor of a bank of template markers rendered with
markerbench.datasets.synthetic.reference.render_reference, whose centres are known. A matched
keypoint then votes for the centre: the template keypoint's offset to its centre, in that
keypoint's scale and orientation frame, carried over to the image keypoint's frame (a
generalised Hough vote). The votes are clustered; the best cluster's weighted mean is the
centre and its summed similarity the score.

Keypoint ``pt`` is in OpenCV's = markerbench's convention (origin at the centre of the
top-left pixel), but only with ``enable_precise_upscale=True``: by default OpenCV's SIFT
doubles the image with a pixel-centre-aligned resize and then halves the coordinates as if
it had not, which puts every keypoint +0.25 px off in x and y (checked in the tests).
"""

from __future__ import annotations

from typing import Any, ClassVar

import cv2
import numpy as np

from markerbench import Detections, Detector, Option
from markerbench.datasets.synthetic.geometry import MarkerParams
from markerbench.datasets.synthetic.reference import render_reference

from ._common import as_gray_u8

#: SIFT descriptors are normalised to an L2 norm of about 512 in OpenCV.
_DESCRIPTOR_NORM = 512.0
_TEMPLATE_SIZE = 24  # the patch size of the paper's data sets


def _template_params() -> MarkerParams:
    """The template bank: the notebook's marker (dark 40, bright 150, background 60) and a
    brighter-background twin, over semi-axes 10-28 px, with and without shear."""
    rows = []
    c = (_TEMPLATE_SIZE - 1) / 2.0
    for sx, sy in [(10, 10), (16, 16), (26, 26), (10, 18), (18, 10), (12, 28), (28, 12)]:
        for r1 in (0.0, np.pi / 8, np.pi / 4):
            for bg in (60.0, 110.0):
                rows.append((c, c, sx, sy, r1, 0.0, 40.0, 150.0, bg))
    a = np.array(rows, dtype=np.float64).T
    return MarkerParams(*a)


class Sift(Detector):
    """SIFT keypoints voting for the marker centre through matches with template markers.

    ``position``: ``vote`` (default, the Hough vote above), ``mean`` (the notebook's mean
    of all keypoint positions) or ``keypoint`` (the best-matching keypoint itself). Score:
    the summed similarity 1 - d/512 of the supporting matches (``vote``, ``mean``) or of the
    best match (``keypoint``).
    """

    name = "sift"
    paper_row = "SIFT"
    paper_difference = ("SIFT: the notebook averaged all keypoint positions; markerbench's sift votes for the centre "
                        "through matches with rendered templates (position=mean reproduces the notebook).")
    description = ("OpenCV SIFT keypoints matched to rendered Secchi templates, voting for the centre; "
                   "score = summed match similarity")
    modes = frozenset({"patch"})
    options = {
        "contrast_threshold": Option(
            0.03, "SIFT contrastThreshold (notebook: 0.03; OpenCV default 0.04)",
            type=float, low=0.0, high=1.0, search=[0.01, 0.02, 0.03, 0.04],
        ),
        "edge_threshold": Option(
            10.0, "SIFT edgeThreshold (notebook and OpenCV default: 10)",
            type=float, low=0.0, high=100.0, search=[5, 10, 20],
        ),
        "sigma": Option(
            1.0, "SIFT sigma of the first octave's Gaussian (notebook: 1.0; OpenCV default 1.6)",
            type=float, low=0.3, high=5.0, search=[0.8, 1.0, 1.2, 1.6],
        ),
        "n_octave_layers": Option(
            4, "SIFT nOctaveLayers: finer scale sampling gives more keypoints to vote (default 4: F1 0.98 vs "
            "0.96 and RMSE 0.16 vs 0.31 px with the notebook's and OpenCV's 3 in this plugin's sanity "
            "check, at ~85 % of the speed; 5 is no better)",
            type=int, low=1, high=12, search=[3, 4, 5, 6, 8],
        ),
        "precise_upscale": Option(
            True, "SIFT enable_precise_upscale: OpenCV's default (False, also the notebook's) upsamples the "
            "first octave so that every keypoint lands +0.25 px off in x and y; True maps index x to 2x. "
            "Not searched: False is a coordinate bug, not a trade-off",
            type=bool,
        ),
        "position": Option(
            "vote", "how the centre is found: template-offset votes, the notebook's mean of keypoint "
            "positions, or the best-matching keypoint's own position",
            type=str, choices=("vote", "mean", "keypoint"), search=["vote", "mean"],
        ),
        "cluster_radius": Option(
            1.5, "votes within this many px of each other support one centre (vote mode)",
            type=float, low=0.1, high=24.0, search=[1.0, 1.5, 2.0, 3.0],
        ),
        "max_distance": Option(
            350.0, "matches with a descriptor distance above this (of ~512 for unrelated ones) are ignored",
            type=float, low=1.0, high=1024.0, search=[250, 300, 350, 400],
        ),
    }

    #: template banks keyed by the SIFT settings (templates are rendered once per setting)
    _bank_cache: ClassVar[dict[tuple, tuple[np.ndarray, np.ndarray]]] = {}

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        c = self.config
        self._key = (int(c["n_octave_layers"]), float(c["contrast_threshold"]),
                     float(c["edge_threshold"]), float(c["sigma"]), bool(c["precise_upscale"]))
        self._sift = cv2.SIFT_create(0, *self._key)
        self._desc, self._offsets = self._bank()
        self._matcher = cv2.BFMatcher(cv2.NORM_L2, crossCheck=False)

    def _bank(self) -> tuple[np.ndarray, np.ndarray]:
        """(M, 128) float32 template descriptors and (M, 2) centre offsets in keypoint frames."""
        cached = self._bank_cache.get(self._key)
        if cached is not None:
            return cached
        params = _template_params()
        imgs = np.clip(np.round(render_reference(params, (_TEMPLATE_SIZE, _TEMPLATE_SIZE), ss=8)), 0, 255)
        descs, offs = [], []
        for img, cx, cy in zip(imgs.astype(np.uint8), params.x, params.y):
            kps, des = self._sift.detectAndCompute(img, None)
            if des is None:
                continue
            for kp, d in zip(kps, des):
                rel = np.array([cx - kp.pt[0], cy - kp.pt[1]]) / kp.size
                offs.append(_rotate(rel, -kp.angle))
                descs.append(d)
        bank = (np.asarray(descs, np.float32).reshape(-1, 128), np.asarray(offs, np.float64).reshape(-1, 2))
        self._bank_cache[self._key] = bank
        return bank

    def detect(self, image: np.ndarray) -> Detections:
        img = as_gray_u8(image, self.name)
        if min(img.shape) < 4 or len(self._desc) == 0:
            return Detections.empty()
        kps, des = self._sift.detectAndCompute(img, None)
        if des is None or len(kps) == 0:
            return Detections.empty()
        matches = self._matcher.match(des, self._desc)  # one per image keypoint, query order
        dist = np.array([m.distance for m in matches])
        tidx = np.array([m.trainIdx for m in matches])
        qidx = np.array([m.queryIdx for m in matches])
        sim = 1.0 - dist / _DESCRIPTOR_NORM
        good = dist <= float(self.config["max_distance"])
        pts = np.array([kps[i].pt for i in qidx], dtype=np.float64)
        mode = self.config["position"]
        if mode == "keypoint":
            if not good.any():
                return Detections.empty()
            order = np.flatnonzero(good)
            return Detections(pts[order], sim[order])
        if mode == "mean":
            score = float(np.sum(sim[good])) if good.any() else 0.0
            return Detections(np.array([[float(np.mean([k.pt[0] for k in kps])),
                                         float(np.mean([k.pt[1] for k in kps]))]]), np.array([score]))
        if not good.any():
            return Detections.empty()
        sel = np.flatnonzero(good)
        votes = np.empty((len(sel), 2))
        for j, i in enumerate(sel):
            kp = kps[qidx[i]]
            votes[j] = np.array(kp.pt) + kp.size * _rotate(self._offsets[tidx[i]], kp.angle)
        w = sim[sel]
        d2 = np.sum((votes[:, None, :] - votes[None, :, :]) ** 2, axis=-1)
        near = d2 <= float(self.config["cluster_radius"]) ** 2
        support = near @ w
        best = int(np.argmax(support))
        members = near[best]
        xy = (w[members] @ votes[members]) / np.sum(w[members])
        return Detections(xy[None], np.array([support[best]]))


def _rotate(v: np.ndarray, angle_deg: float) -> np.ndarray:
    """Rotate (x, y) by ``angle_deg`` in image coordinates, the sense of KeyPoint.angle."""
    t = np.deg2rad(angle_deg)
    c, s = np.cos(t), np.sin(t)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])
