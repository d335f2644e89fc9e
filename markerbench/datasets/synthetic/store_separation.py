"""``store-separation``: a synthetic high-speed video of a store released from a pylon (frame mode).

The paper's flight-test setting: Secchi-disk markers on a store, its pylon and the wing,
filmed by a high-speed camera on the fuselage. Each split (train, tune, test) is its own
release (its own seeded trajectory, shake and lighting); frame i of a split is at time
t = i / fps. Geometry, trajectory and ground truth: ``store_scene``; rendering:
``store_render``.

Scene (metres; airframe frame A: x forward, y starboard/outboard, z down, origin on the
wing's lower surface at the fuselage side, at the pylon's mid station):

* wing: the lower-surface panel z = 0, x in [-1.7, 1.5], y in [0.3, 8.0];
* pylon: a box x in [-0.55, 0.55], y in 3.0 +- 0.06, z in [0, 0.32];
* store: a 64-sided polyhedral cylinder of radius 0.18 (store frame x from -1.30 to 0.80)
  with a cone to a blunt tip (radius 0.03 at x = 1.30); attached, its axis is at
  (0, 3.0, 0.50) in A, its top touching the pylon;
* camera: at (-0.95, 0.05, 1.55) in A (below the wing, inboard, slightly aft), looking at
  (0.05, 3.0, 0.95), image y ~ airframe down, so the store's nose is to the left; pinhole
  with f = 760 px x (width / 1280), principal point 0.004 W right / 0.003 H up of the
  image centre, distortion (k1, k2, p1, p2, k3) = (-0.10, 0.02, 0.0006, -0.0004, 0).
  Attached, the store spans about half the frame width.

Markers (``marker_layout()``): flat Secchi-disk stickers, each a disc of radius r in its
own plane with axes u, v and normal n = u x v (dark where u v > 0), tangent to its surface:
ids 0-9 on the store's camera-facing side (r = 40 mm; stations x = -1.05 .. 0.70 along the
axis, circumferential angles -28 .. 62 deg from inboard toward down), 100-102 on the
pylon's inboard face and 103 on its bottom face (r = 30 mm; 103 hidden by the attached
store, revealed as it drops), 200-205 on the wing's lower surface (r = 40 mm; 200-202
inboard of the pylon; 204 and 205 outboard, hidden by the attached store and revealed as
it drops; 203 far outboard and very oblique, hidden while the falling store passes in
front of it). Each marker's ``xyz`` and ``normal`` are in its body's frame: store markers in
the STORE frame (origin on the axis at the reference station, x to the nose, y starboard,
z down when attached), so solvePnP on the store markers gives the store pose; pylon
markers in the pylon frame (airframe axes, origin at the centre of the pylon's bottom
face, (0, 3.0, 0.32) in A); wing markers in A.

Trajectory (per split, drawn from ``block_rng(seed, split, 0)``; ranges in the manifest):
attached until a release time U(0.08, 0.12) s; then a (1 - cos) ejector push of U(0.04,
0.06) s to U(0.4, 0.9) m/s plus a downward acceleration U(0.4, 1.6) m/s^2 (drop about
0.7-1.9 m at 1.1 s after release), aft drift, small lateral drift; pitch nose down
U(4, 14) deg at 1.1 s (part with the ejector, part quadratic) plus a 2-4 Hz oscillation;
yaw and roll of a few degrees (quadratic plus oscillations). Everything is smooth in t.
The camera shakes: a rotation about its own axes of U(0.05, 0.2) deg amplitude at
U(15, 45) Hz (plus a second harmonic) per axis, so the whole view vibrates.

Rendering (``store_render``): sky/ground background by ray elevation; wing, pylon faces
and store silhouette as polygons with exact anti-aliased coverage, the pylon flat-shaded,
the store smoothly shaded (hemispheric sky/ground light plus a seeded sun); painter's
order wing, pylon, store (the camera is below the plane z = 0.32 that separates pylon and
store, so the store is in front of the pylon and both are in front of the wing: the store
hides marker 103 and the outboard wing markers; a marker behind a nearer body's edge
shows exactly its unhidden part). Markers rendered exactly: ``supersample`` x
``supersample`` rays per pixel of each marker's box (sample k of pixel j at x = j + (k +
0.5)/S - 0.5) undistorted, intersected with the sticker's plane and classified, then
averaged (with S = 4 an edge pixel's grey is quantised to 1/16 of the contrast, unbiased).
Motion blur: ``subframes`` complete renders at times spread evenly over ``exposure_s``
centred on t, averaged; the default exposure is 2 ms (1/500 s), since at 1/2000 s the
store moves under 0.3 px per exposure: at 2 ms late frames blur by 1-2 px (store motion
and camera shake; meta ``blur``). Light and sensor: grey
levels are gamma-encoded radiances (gamma U(1.8, 2.6), mixing at edges in encoded
values, as the patch generators do); a global gain drifting in time (slow sinusoid plus a
trend, and a per-frame flicker of 0.4 %) times an exponential light gradient across the
frame (drifting slowly); Gaussian sensor noise of sigma U(2, 4) grey levels x ``noise``;
clipped and rounded. Per-frame draws come from ``block_rng(seed, split, 1 + i)``, so
frame i is a pure function of (seed, split, i, options) and frames render independently.

Ground truth (time t, the middle of the exposure): ``points`` (M, 2) = the visible markers'
centres projected with cv2.projectPoints (with distortion; pixel-centre convention),
``ids`` (M,) int64 ascending. A marker is visible iff it faces the camera (normal . view
< 0) within 80 deg of its normal, its centre projects at least 2 px inside the image
edges (1.5 <= x <= W - 2.5, same for y, as in secchi-frames), no other body (ray cast
against the same polyhedra that are drawn) covers its centre, and at least 70 % of its
disc (256 area-uniform points) is both unoccluded and inside the image. ``truth(split,
i)`` gives every marker's projection, visible fraction and the reason it was dropped.

Per-frame ``meta``: frame, time_s, attached, the store pose relative to the camera
(store_rvec_x/y/z, store_tvec_x/y/z, metres: X_cam = R(rvec) X_store + tvec), the store
pose in the airframe relative to its attached pose (drop_m down, aft_m, lateral_m,
pitch_deg with nose up positive so a nose-down pitch is negative, yaw_deg, roll_deg),
gain, blur (px: the largest image motion of a store marker centre during the exposure),
noise (sigma), exposure_s, n_visible, n_occluded.

Tracker API: ``camera_matrix`` (3, 3), ``dist_coeffs`` (5,) (OpenCV order k1, k2, p1, p2,
k3), ``marker_layout()``, ``pose(split, i)`` / ``poses(split)`` (camera-from-store rvec,
tvec), ``body_pose(split, i, body)`` (camera-from-body rvec, tvec for "store", "pylon",
"wing"), ``nominal_pose(body)`` (the installation pose: attached, no shake),
``frame(split, i)`` (one Sample) and ``sequence(split)`` (the drawn parameters).

Generation rate: about 90-120 ms of CPU per 1280x1024 frame on one core (Zen 4), i.e.
8-11 frames/s; the ray map (~1 s) is computed once per dataset object.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any, ClassVar, Iterator, Mapping

import numpy as np

from markerbench.dataset import SPLITS, Chunk, Dataset, Sample, block_rng
from markerbench.errors import UsageError
from markerbench.options import Option
from markerbench.paths import data_dir
from markerbench.datasets.synthetic import store_scene as sc
from markerbench.datasets.synthetic.store_render import FrameRenderer, Lens, distort

DEFAULT_CHUNK = 8
MAX_CHUNK_BYTES = 128 * 2**20
#: Frames whose checksums the manifest pins (at CHECKSUM_OPTIONS, every split).
CHECKSUM_FRAMES = (0, 5)
CHECKSUM_OPTIONS = {"width": 320, "height": 256}

OPTIONS: dict[str, Option] = {
    "width": Option(1280, "frame width in px (the focal length scales with it)", int, low=32, high=8192),
    "height": Option(1024, "frame height in px", int, low=32, high=8192),
    "fps": Option(200.0, "frame rate; frame i is at t = i / fps", float, low=1.0, high=1e6),
    "n_frames": Option(240, "frames per split (the sequence length)", int, low=1, high=10**6),
    "exposure_s": Option(0.002, "exposure time in s (motion blur; 0 = none); at most 1 / fps", float,
                         low=0.0, high=1.0),
    "subframes": Option(4, "renders averaged over the exposure (motion blur)", int, low=1, high=64),
    "noise": Option(1.0, "factor on the sensor noise sigma (U(2, 4) grey levels per split); 0 = none", float,
                    low=0.0, high=16.0),
    "shake": Option(1.0, "factor on the camera shake amplitude; 0 = a still camera", float, low=0.0, high=16.0),
    "supersample": Option(4, "marker supersampling per axis (S x S rays per pixel)", int, low=1, high=16),
}


class StoreSeparation(Dataset):
    """A store released from a pylon under a wing, seen by a high-speed fuselage camera."""

    name: ClassVar[str] = "store-separation"
    version: ClassVar[str] = "1"
    mode: ClassVar[str] = "frame"
    description: ClassVar[str] = ("synthetic high-speed video of a store separation: Secchi disks on store, pylon "
                                  "and wing; perspective, lens distortion, shake, motion blur, occlusion")
    options: ClassVar[Mapping[str, Option]] = OPTIONS
    default_seed: ClassVar[int] = 0

    def __init__(self, seed: int | None = None, **options: Any) -> None:
        super().__init__(seed=seed, **options)
        c = self.config
        if c["exposure_s"] > 1.0 / c["fps"] + 1e-12:
            raise UsageError(f"dataset {self.name}: exposure_s={c['exposure_s']} is longer than the frame "
                             f"interval 1/fps = {1.0 / c['fps']:.6g} s")
        self.width, self.height = int(c["width"]), int(c["height"])
        self.camera_matrix = sc.camera_matrix(self.width, self.height)
        self.dist_coeffs = sc.DIST_COEFFS.copy()
        self._markers = sc.make_markers()
        self._bodies = sc.make_bodies()
        self._renderer: FrameRenderer | None = None
        self._params: dict[str, sc.SequenceParams] = {}

    @property
    def image_shape(self) -> tuple[int, int]:  # type: ignore[override]
        return (self.height, self.width)

    # -- the tracker's view ---------------------------------------------------------------

    def marker_layout(self) -> dict[int, dict[str, Any]]:
        """id -> {"body", "xyz" (3,), "normal" (3,), "u", "v" (in-plane axes), "radius_m"}, body frames."""
        return {m.id: {"body": m.body, "xyz": m.centre.copy(), "normal": m.normal.copy(), "u": m.u.copy(),
                       "v": m.v.copy(), "radius_m": m.radius} for m in self._markers}

    def sequence(self, split: str) -> sc.SequenceParams:
        """The split's trajectory, shake and lighting parameters (block_rng(seed, split, 0))."""
        self.check_split(split)
        if split not in self._params:
            self._params[split] = sc.draw_sequence(block_rng(self.seed, split, 0))
        return self._params[split]

    def time(self, i: int) -> float:
        return int(i) / float(self.config["fps"])

    def body_pose(self, split: str, i: int, body: str) -> tuple[np.ndarray, np.ndarray]:
        """Camera-from-body (rvec (3,), tvec (3,) m) at frame i: X_cam = R(rvec) X_body + tvec."""
        if body not in self._bodies:
            raise UsageError(f"dataset {self.name}: unknown body {body!r}; bodies are {', '.join(self._bodies)}")
        r, t = sc.camera_from_body(self.sequence(split), self.time(i), body, self.config["shake"])
        return sc.matrix_rotvec(r), t

    def nominal_pose(self, body: str) -> tuple[np.ndarray, np.ndarray]:
        """The installation pose (camera-from-body rvec, tvec): no shake, the store attached."""
        if body not in self._bodies:
            raise UsageError(f"dataset {self.name}: unknown body {body!r}; bodies are {', '.join(self._bodies)}")
        r, t = sc.camera_from_body(self.sequence("test"), 0.0, body, shake=0.0)
        return sc.matrix_rotvec(r), t

    def pose(self, split: str, i: int) -> tuple[np.ndarray, np.ndarray]:
        """The store's true pose relative to the camera at frame i (rvec, tvec)."""
        return self.body_pose(split, i, "store")

    def poses(self, split: str, body: str = "store") -> tuple[np.ndarray, np.ndarray]:
        """(n_frames, 3) rvecs and (n_frames, 3) tvecs of the whole split."""
        rt = [self.body_pose(split, i, body) for i in range(self.size(split))]
        return np.array([r for r, _ in rt]).reshape(-1, 3), np.array([t for _, t in rt]).reshape(-1, 3)

    # -- streaming ------------------------------------------------------------------------

    def size(self, split: str) -> int:
        self.check_split(split)
        return int(self.config["n_frames"])

    def iter_chunks(self, split: str, n: int, chunk_size: int | None = None, start: int = 0) -> Iterator[Chunk]:
        """Frames ``start .. start+n-1`` of ``split`` (capped at n_frames), in chunks of ``chunk_size``.

        Each frame is rendered on its own when its chunk is made, so memory holds one chunk
        (at most MAX_CHUNK_BYTES of pixels, whatever chunk_size asks).
        """
        self.check_split(split)
        for label, value, low in (("n", n, 0), ("start", start, 0),
                                  ("chunk_size", DEFAULT_CHUNK if chunk_size is None else chunk_size, 1)):
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < low:
                raise UsageError(f"dataset {self.name}: {label} must be an integer >= {low}, got {value!r}")
        size = DEFAULT_CHUNK if chunk_size is None else int(chunk_size)
        size = max(1, min(size, MAX_CHUNK_BYTES // (self.width * self.height)))
        total = self.size(split)
        first, last = min(int(start), total), min(int(start) + int(n), total)
        return self._stream(split, first, last, size)

    def _stream(self, split: str, first: int, last: int, size: int) -> Iterator[Chunk]:
        for lo in range(first, last, size):
            hi = min(lo + size, last)
            frames = [self._frame(split, i) for i in range(lo, hi)]
            keys = list(frames[0][3])
            yield Chunk(index=np.arange(lo, hi, dtype=np.int64), images=np.stack([f[0] for f in frames]),
                        points=[f[1] for f in frames], ids=[f[2] for f in frames],
                        meta={k: np.array([f[3][k] for f in frames]) for k in keys})

    def frame(self, split: str, i: int) -> Sample:
        """Frame i of ``split`` (the same bytes as through ``iter_chunks``)."""
        self.check_split(split)
        if not 0 <= int(i) < self.size(split):
            raise UsageError(f"dataset {self.name}: frame {i} is outside the split (n_frames={self.size(split)})")
        image, points, ids, meta = self._frame(split, int(i))
        return Sample(image=image, points=points, ids=ids, meta=meta)

    def renderer(self) -> FrameRenderer:
        if self._renderer is None:
            lens = Lens(self.camera_matrix, self.dist_coeffs, self.width, self.height)
            self._renderer = FrameRenderer(lens, self.config["supersample"])
        return self._renderer

    def truth(self, split: str, i: int) -> sc.Truth:
        """Ground truth of frame i with per-marker diagnostics (visible fraction, reason)."""
        return sc.ground_truth(self.sequence(split), self.time(i), self.camera_matrix, self.dist_coeffs,
                               self.width, self.height, self._markers, self._bodies, self.config["shake"])

    def _frame(self, split: str, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """(image, points, ids, meta) of frame i: a pure function of (seed, split, i, options)."""
        c = self.config
        p = self.sequence(split)
        t = self.time(i)
        image, info = self.renderer().render(p, t, c["exposure_s"], c["subframes"], c["shake"], c["noise"],
                                             block_rng(self.seed, split, 1 + int(i)))
        truth = self.truth(split, i)
        state = sc.store_state(p, t)
        rvec, tvec = self.pose(split, i)
        meta: dict[str, Any] = {
            "frame": int(i), "time_s": t, "attached": int(t <= p["release_s"]),
            **{f"store_rvec_{a}": float(v) for a, v in zip("xyz", rvec)},
            **{f"store_tvec_{a}": float(v) for a, v in zip("xyz", tvec)},
            "drop_m": float(state.offset[2]), "aft_m": float(-state.offset[0]), "lateral_m": float(state.offset[1]),
            "pitch_deg": math.degrees(state.pitch), "yaw_deg": math.degrees(state.yaw),
            "roll_deg": math.degrees(state.roll), "gain": float(info["gain"]), "blur": self._blur(p, t),
            "noise": float(info["noise"]), "exposure_s": float(c["exposure_s"]),
            "n_visible": int(len(truth.ids)), "n_occluded": int(np.sum(truth.reason == sc.REASON_OCCLUDED)),
        }
        return image, truth.points, truth.ids, meta

    def _blur(self, p: sc.SequenceParams, t: float) -> float:
        """Largest image displacement (px) of a store marker centre during the exposure."""
        e = float(self.config["exposure_s"])
        if e <= 0:
            return 0.0
        obj = np.array([m.centre for m in self._markers if m.body == "store"])
        ends = []
        for tk in (t - e / 2, t + e / 2):
            r, tv = sc.camera_from_body(p, tk, "store", self.config["shake"])
            xc = obj @ r.T + tv
            ends.append(np.stack(distort(xc[:, 0] / xc[:, 2], xc[:, 1] / xc[:, 2], self.camera_matrix,
                                         self.dist_coeffs), axis=1))
        return float(np.max(np.hypot(*(ends[1] - ends[0]).T)))

    # -- records ----------------------------------------------------------------------------

    def describe(self) -> dict[str, Any]:
        out = super().describe()
        out.update({"frame_size": [self.width, self.height], "camera_matrix": self.camera_matrix.tolist(),
                    "dist_coeffs": self.dist_coeffs.tolist(), "sizes": {s: self.size(s) for s in SPLITS}})
        return out

    def manifest(self) -> dict[str, Any]:
        """Everything that pins this dataset's bytes, with checksums of a few small frames per split."""
        cls = type(self)
        small = cls(seed=self.seed, **CHECKSUM_OPTIONS)
        return {
            "name": cls.name,
            "version": cls.version,
            "mode": cls.mode,
            "description": cls.description,
            "default_seed": cls.default_seed,
            "coordinates": "(x, y) px, origin at the centre of the top-left pixel",
            "shape": [OPTIONS["height"].default, OPTIONS["width"].default],
            "layout": ("each split is one release; frame i at t = i / fps; sequence parameters from "
                       "block_rng(seed, split, 0), frame i's flicker and noise from block_rng(seed, split, 1 + i)"),
            "rendering": ("polygons with exact box-filter coverage; markers by S x S supersampled ray casting "
                          "through the lens (markerbench.datasets.synthetic.store_render)"),
            "camera_steps": [
                "subframes renders at times spread evenly over exposure_s centred on t, averaged (exposure 0: one)",
                "x gain(t) x flicker x exp(gx X + gy Y) light gradient (X, Y: pixel offsets from the centre / W)",
                "+ N(0, sigma^2) grey levels, sigma = noise_sigma_grey x option noise (the frame's last draw)",
                "clipped to 0..255, rounded (np.rint) to uint8",
            ],
            "meta_keys": ["frame", "time_s", "attached", "store_rvec_x", "store_rvec_y", "store_rvec_z",
                          "store_tvec_x", "store_tvec_y", "store_tvec_z", "drop_m", "aft_m", "lateral_m",
                          "pitch_deg", "yaw_deg", "roll_deg", "gain", "blur", "noise", "exposure_s", "n_visible",
                          "n_occluded"],
            "scene": {
                "frames": "airframe: x forward, y starboard, z down (m); camera: OpenCV",
                "wing_panel": {"x": list(sc.WING_X), "y": list(sc.WING_Y), "z": 0.0},
                "pylon_box": {"x": list(sc.PYLON_X), "y": [sc.PYLON_Y - sc.PYLON_HALF_WIDTH,
                                                            sc.PYLON_Y + sc.PYLON_HALF_WIDTH],
                              "z": [0.0, sc.PYLON_DEPTH]},
                "store": {"radius": sc.STORE_RADIUS, "tail_x": sc.STORE_TAIL_X, "nose_x": sc.STORE_NOSE_X,
                          "tip_x": sc.STORE_TIP_X, "tip_radius": sc.STORE_TIP_RADIUS, "sides": sc.STORE_SIDES,
                          "attached_origin": sc.STORE_ATTACHED.tolist()},
                "camera_position": sc.CAMERA_POSITION.tolist(), "camera_target": sc.CAMERA_TARGET.tolist(),
                "focal_px_at_width_1280": sc.FOCAL_REF, "principal_offset": list(sc.PRINCIPAL_OFFSET),
                "dist_coeffs": sc.DIST_COEFFS.tolist(), "albedo": dict(sc.ALBEDO),
            },
            "camera_matrix_default": sc.camera_matrix(OPTIONS["width"].default, OPTIONS["height"].default).tolist(),
            "markers": {str(k): {"body": v["body"], "xyz": _r(v["xyz"]), "normal": _r(v["normal"]),
                                 "u": _r(v["u"]), "radius_m": v["radius_m"]} for k, v in self.marker_layout().items()},
            "distribution": sc.DISTRIBUTION,
            "visibility": {"max_view_angle_deg": sc.MAX_VIEW_ANGLE_DEG, "frame_margin_px": sc.FRAME_MARGIN_PX,
                           "visible_fraction": sc.VISIBLE_FRACTION, "disc_samples": sc.DISC_SAMPLES},
            "options": {k: o.describe() for k, o in OPTIONS.items()},
            "checksums": {split: dict(frame_checksums(small, split, CHECKSUM_FRAMES), options=CHECKSUM_OPTIONS)
                          for split in SPLITS},
        }


def _r(v: np.ndarray) -> list[float]:
    return [round(float(x), 12) for x in v]


def frame_checksums(ds: StoreSeparation, split: str, frames: tuple[int, ...]) -> dict[str, Any]:
    """sha256 of the frames' image bytes and of their truth (count, ids, points rounded to 1e-6 px).

    Points are rounded before hashing so that last-bit differences of cv2.projectPoints
    between builds do not change the checksum; the images are hashed exactly.
    """
    hi, hp = hashlib.sha256(), hashlib.sha256()
    for i in frames:
        image, points, ids, _ = ds._frame(split, i)
        hi.update(np.ascontiguousarray(image, dtype=np.uint8).tobytes())
        hp.update(np.int64(len(points)).astype("<i8").tobytes())
        hp.update(np.ascontiguousarray(ids, dtype="<i8").tobytes())
        hp.update(np.ascontiguousarray(np.round(points, 6) + 0.0, dtype="<f8").tobytes())
    return {"seed": ds.seed, "frames": list(frames), "images_sha256": hi.hexdigest(), "points_sha256": hp.hexdigest()}


def manifest_path() -> Path:
    return data_dir() / StoreSeparation.name / f"v{StoreSeparation.version}.json"


def write_manifest() -> Path:
    """Regenerate datasets/store-separation/v1.json (python -m markerbench.datasets.synthetic.store_separation)."""
    path = manifest_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(StoreSeparation().manifest(), indent=2) + "\n")
    return path


if __name__ == "__main__":
    print(write_manifest())
