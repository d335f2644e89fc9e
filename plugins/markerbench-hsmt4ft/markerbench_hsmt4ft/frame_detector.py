"""Whole-frame detectors (paper Sec. III-E, Fig. 7): one ONNX Runtime run per frame + NMS in numpy.

The network maps a float32 (1, 1, H, W) frame in [0, 1] to a (3, H', W') map: window
(j, i) is the 24x24 window with top-left (s*j, s*i) (s = the map's stride), and its
outputs are the patch model's (x, y, P): x, y sigmoid-normalised in the window's
pixel-edge units, so its candidate centre is ``(s*j + x*24 - 0.5, s*i + y*24 - 0.5)``
in markerbench's pixel-centre convention, with confidence P.

Decoding (:func:`decode_map`), all numpy:

1. peaks: windows whose P is >= ``min_confidence`` and the maximum of P within
   ``nms_radius`` px on the map (a square neighbourhood); a marker is seen by many
   neighbouring windows, and their sigmoids often saturate at 1.0, so ties are ordered
   by how centred the window's prediction is (then by position, deterministically);
2. duplicates: in that order, a peak whose predicted centre lies within ``dedup_px``
   of an already kept one is dropped;
3. refinement (``refine``): "peak" keeps the peak window's prediction; "cluster"
   averages the predictions of every window near the peak (P >= ``min_confidence``,
   prediction inside the window) that lie within ``cluster_px`` of the current
   position, weighted by P, and repeats that ``iterations`` times from the new
   position (mean shift; the first step starts at the peak's prediction); "centred"
   does the same with weights P * exp(-d^2 / 2 sigma^2), d the distance of the
   prediction from the window's centre, sigma = 4 px (windows that see the marker near
   their middle, as in training, count more);
4. score (``score``): "peak" = P of the peak window, "cluster" = the mean P of its
   cluster times the fraction of the windows that could see it that agree
   (in [0, 1]; separates saturated peaks);
5. a last duplicate pass on the refined positions.

Then the optional second stages (``repatch``, ``refine_net``) and the last stage
(``subpix``), which moves each detection to the image's X-corner, seeded at the
network's point: "cornersubpix" (cv2.cornerSubPix, ``subpix_win``), "saddle"
(:func:`markerbench.toolkit.saddle.saddle_refine_points`: a Gaussian-weighted quadratic
fitted to the smoothed frame around the point, moved to its saddle) or "none" (the
network's own position). Either refiner keeps the network's point where it fails
(cornerSubPix: leaves the frame or is not finite; the saddle fit: does not end on a
converged saddle) or would move it farther than ``max_shift``. Scores stay the
network's.

Frames smaller than 24x24 give no detection. No torch at inference.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, ClassVar, Sequence

import numpy as np

from markerbench import Detections, Detector
from markerbench.options import Option
from markerbench.toolkit.saddle import DEFAULT_HALF_WINDOW, DEFAULT_SIGMA, DEFAULT_WINDOW_SIGMA, saddle_refine

from .catalog import FRAME_SPECS, MODELS_DIR, PATCH, FrameSpec, manifest_path, onnx_path
from .onnx_detector import LazySession
from .subpix_refine import DEFAULT_MAX_SHIFT

#: Pixels per ONNX Runtime call when frames of one size are batched.
MAX_BATCH_PIXELS = 1 << 21
CENTRED_SIGMA_PX = 4.0
#: Windows whose prediction falls this far outside them are ignored in refinement.
WINDOW_SLACK_PX = 2.0

#: Values of ``subpix`` (the last stage).
SUBPIX_STAGES = ("cornersubpix", "saddle", "none")

FRAME_OPTIONS: dict[str, Option] = {
    "min_confidence": Option(0.05, "floor on a peak's confidence P (low, so the threshold sweep and AP see the "
                                   "whole ranking)", float, 0.0, 1.0),
    "nms_radius": Option(4.0, "peaks are the maximum of P within this many px on the map (square)", float, 0.0, 24.0),
    "refine": Option("cluster", "position: 'peak' (the peak window's prediction), 'cluster' (P-weighted mean of "
                                "the agreeing windows), 'centred' (as cluster, weights favouring windows that see "
                                "the marker near their centre)", str, choices=("peak", "cluster", "centred")),
    "cluster_px": Option(2.5, "windows whose prediction lies within this many px of the cluster's position join it",
                         float, 0.0, 12.0),
    "iterations": Option(3, "refinement steps (mean shift: the cluster is re-gathered around each new position)",
                         int, 1, 10),
    "dedup_px": Option(4.0, "of two detections closer than this (px) only the higher-scored is kept", float, 0.0, 24.0),
    "repatch": Option(False, "second stage: re-run the network on the 24x24 crop centred on each detection (the "
                             "patch model exactly: for a 24x24 input the whole-frame network is the patch network) "
                             "and take its position", bool),
    "refine_net": Option("", "second stage, all CNN: a shipped patch model (e.g. hsmt4ft-s2-refine) run on the "
                             "24x24 crop centred on each detection, whose position is taken ('' = off; after "
                             "repatch, before the subpix stage)", str),
    "score": Option("cluster", "score: 'peak' (P of the peak window) or 'cluster' (mean P of its cluster times the "
                               "fraction of windows that agree)", str, choices=("peak", "cluster")),
    "subpix": Option("cornersubpix", "last stage, beyond the paper: move each detection to the image's X-corner "
                                     "from the network's point with 'cornersubpix' (cv2.cornerSubPix, subpix_win) or "
                                     "'saddle' (markerbench.toolkit.saddle_refine_points, the saddle_* options), or "
                                     "'none' (the network's own position)", str, choices=SUBPIX_STAGES),
    "subpix_win": Option(4, "subpix=cornersubpix: the cv2.cornerSubPix half-window in px (4: a 9x9 window, the "
                            "patch hybrid's, chosen on synthetic-easy's tune split; 0 = off, the network's own "
                            "position)", int, 0, 16),
    "max_shift": Option(DEFAULT_MAX_SHIFT, "last stage: a refinement that would move a detection farther than "
                                           "this (px) from the network's point keeps the network's point",
                        float, 0.0, 12.0),
    "saddle_sigma": Option(DEFAULT_SIGMA, "subpix=saddle: Gaussian smoothing of the frame before the fit, px (0 = "
                                          "none; the toolkit's default)", float, 0.0, 5.0),
    "saddle_half_window": Option(DEFAULT_HALF_WINDOW, "subpix=saddle: half-size of the fit window, px (window "
                                                      "2*saddle_half_window+1)", int, 1, 10),
    "saddle_window_sigma": Option(DEFAULT_WINDOW_SIGMA, "subpix=saddle: standard deviation of the fit's Gaussian "
                                                        "weights, px (0 = uniform)", float, 0.0, 20.0),
}


def _max_filter(a: np.ndarray, r: int) -> np.ndarray:
    """Max over the (2r+1)^2 square around each cell (separable; -inf outside)."""
    if r <= 0:
        return a
    h, w = a.shape
    p = np.pad(a, r, mode="constant", constant_values=-np.inf)
    rows = p[:, :w].copy()
    for k in range(1, 2 * r + 1):
        np.maximum(rows, p[:, k : k + w], out=rows)
    out = rows[:h].copy()
    for k in range(1, 2 * r + 1):
        np.maximum(out, rows[k : k + h], out=out)
    return out


def _greedy_dedup(xy: np.ndarray, radius: float) -> np.ndarray:
    """Indices of ``xy`` (already in priority order) kept when each drops later ones within ``radius``."""
    if len(xy) == 0 or radius <= 0:
        return np.arange(len(xy))
    cell = float(radius)
    grid: dict[tuple[int, int], list[int]] = {}
    keep: list[int] = []
    r2 = radius * radius
    for i, (x, y) in enumerate(xy):
        cx, cy = int(np.floor(x / cell)), int(np.floor(y / cell))
        clash = False
        for gx in (cx - 1, cx, cx + 1):
            for gy in (cy - 1, cy, cy + 1):
                for j in grid.get((gx, gy), ()):
                    dx, dy = xy[j, 0] - x, xy[j, 1] - y
                    if dx * dx + dy * dy < r2:
                        clash = True
                        break
                if clash:
                    break
            if clash:
                break
        if not clash:
            keep.append(i)
            grid.setdefault((cx, cy), []).append(i)
    return np.array(keep, dtype=np.int64)


def decode_map(out: np.ndarray, stride: int, min_confidence: float = 0.05, nms_radius: float = 4.0,
               refine: str = "cluster", cluster_px: float = 2.5, dedup_px: float = 4.0,
               score: str = "cluster", iterations: int = 3) -> Detections:
    """Detections from one (3, H', W') map of (x, y, P) per window (see the module docstring)."""
    out = np.asarray(out, dtype=np.float64)
    if out.ndim != 3 or out.shape[0] < 3 or out.shape[1] == 0 or out.shape[2] == 0:
        return Detections.empty()
    s = float(stride)
    _, hm, wm = out.shape
    finite = np.isfinite(out).all(axis=0)
    conf = np.where(finite, out[2], 0.0)
    c = (PATCH - 1) / 2.0
    jj = np.arange(wm, dtype=np.float64)[None, :] * s
    ii = np.arange(hm, dtype=np.float64)[:, None] * s
    lx = np.where(finite, out[0] * PATCH - 0.5, c)  # prediction inside the window
    ly = np.where(finite, out[1] * PATCH - 0.5, c)
    px = jj + lx
    py = ii + ly
    r = int(np.floor(nms_radius / s + 1e-9))
    peak = (conf >= min_confidence) & (conf >= _max_filter(conf, r))
    pi, pj = np.nonzero(peak)
    if len(pi) == 0:
        return Detections.empty()
    off2 = (lx - c) ** 2 + (ly - c) ** 2  # how far from the window's centre the prediction is
    order = np.lexsort((pj, pi, off2[pi, pj], -conf[pi, pj]))
    pi, pj = pi[order], pj[order]
    xy0 = np.stack([px[pi, pj], py[pi, pj]], axis=1)
    keep = _greedy_dedup(xy0, dedup_px)
    pi, pj, xy0 = pi[keep], pj[keep], xy0[keep]
    sc = conf[pi, pj].copy()
    xy = xy0.copy()
    if refine != "peak" or score == "cluster":
        # every window that can contain a marker seen by the peak window is within R cells of it
        rr = int(np.ceil(PATCH / s))
        d = np.arange(-rr, rr + 1)
        inside = ((lx >= -WINDOW_SLACK_PX) & (lx <= PATCH - 1 + WINDOW_SLACK_PX)
                  & (ly >= -WINDOW_SLACK_PX) & (ly <= PATCH - 1 + WINDOW_SLACK_PX))
        ok = (conf >= min_confidence) & inside
        wts = conf if refine != "centred" else conf * np.exp(-off2 / (2.0 * CENTRED_SIGMA_PX ** 2))
        span = max(1.0, (PATCH - 2 * 4) / s) ** 2  # windows that see a marker in the training range [4, 20]
        for k0 in range(0, len(pi), 256):
            ki, kj = pi[k0 : k0 + 256], pj[k0 : k0 + 256]
            gi = ki[:, None, None] + d[None, :, None]
            gj = kj[:, None, None] + d[None, None, :]
            valid = (gi >= 0) & (gi < hm) & (gj >= 0) & (gj < wm)
            gi, gj = np.clip(gi, 0, hm - 1), np.clip(gj, 0, wm - 1)
            cx, cy = px[gi, gj], py[gi, gj]
            base = valid & ok[gi, gj]
            wk = np.where(base, wts[gi, gj], 0.0)
            ref = xy0[k0 : k0 + 256].copy()
            for _ in range(max(1, int(iterations)) if refine != "peak" else 1):
                near = base & ((cx - ref[:, 0, None, None]) ** 2 + (cy - ref[:, 1, None, None]) ** 2
                               <= cluster_px ** 2)
                near[:, rr, rr] = True  # the peak itself always belongs to its cluster
                if refine == "peak":
                    break
                w = np.where(near, wk, 0.0)
                tot = w.sum(axis=(1, 2))
                good = tot > 0
                xr = (w * cx).sum(axis=(1, 2))
                yr = (w * cy).sum(axis=(1, 2))
                ref[good] = np.stack([xr[good] / tot[good], yr[good] / tot[good]], axis=1)
            xy[k0 : k0 + 256] = ref
            if score == "cluster":
                pc = np.where(near, conf[gi, gj], 0.0)
                n = near.sum(axis=(1, 2))
                sc[k0 : k0 + 256] = pc.sum(axis=(1, 2)) / n * np.minimum(1.0, n / span)
    if score == "cluster" or refine != "peak":
        order = np.argsort(-sc, kind="stable")
        xy, sc = xy[order], sc[order]
        keep = _greedy_dedup(xy, dedup_px)
        xy, sc = xy[keep], sc[keep]
    return Detections(xy, sc)


def read_frame_manifest(spec: FrameSpec, models_dir: Path | None = None) -> dict[str, Any]:
    path = manifest_path(spec.model, models_dir)
    try:
        return json.loads(path.read_text()) if path.exists() else {}
    except (OSError, ValueError):
        return {}


class OnnxFrameDetector(LazySession, Detector):
    """Base of the whole-frame CNN detectors: one fully convolutional ONNX model, any frame size."""

    model_path: ClassVar[Path]
    spec: ClassVar[FrameSpec]
    stride: ClassVar[int] = 1
    modes: ClassVar[frozenset[str]] = frozenset({"frame"})
    input_shape: ClassVar[tuple[int, int] | None] = None
    options = FRAME_OPTIONS
    batch_size: int = 1

    def run_map(self, x: np.ndarray) -> np.ndarray:
        """float32 (B, 1, H, W) in [0, 1] -> (B, 3, H', W') window map."""
        return np.asarray(self.session.run([self._output], {self._input: x})[0])

    def decode(self, out: np.ndarray) -> Detections:
        c = self.config
        return decode_map(out, self.stride, c["min_confidence"], c["nms_radius"], c["refine"], c["cluster_px"],
                          c["dedup_px"], c["score"], c["iterations"])

    def detect(self, image: np.ndarray) -> Detections:
        image = np.asarray(image)
        if image.ndim != 2:
            raise ValueError(f"{self.name}: expected a 2-D image, got shape {image.shape}")
        return self.detect_batch(image[None])[0]

    def detect_batch(self, images: np.ndarray | Sequence[np.ndarray]) -> list[Detections]:
        if not isinstance(images, np.ndarray):
            ims = [np.asarray(im) for im in images]
            if len({im.shape for im in ims}) > 1:
                return [self.detect(im) for im in ims]
            images = np.stack(ims) if ims else np.zeros((0, PATCH, PATCH), np.uint8)
        if images.ndim != 3:
            raise ValueError(f"{self.name}: expected a B x H x W batch, got shape {images.shape}")
        b, h, w = images.shape
        if b == 0:
            return []
        if h < PATCH or w < PATCH:
            return [Detections.empty() for _ in range(b)]
        per = max(1, MAX_BATCH_PIXELS // (h * w))
        result: list[Detections] = []
        for k in range(0, b, per):
            x = images[k : k + per].astype(np.float32)  # a copy: the caller's images are never touched
            x *= np.float32(1.0 / 255.0)
            maps = self.run_map(x.reshape(len(x), 1, h, w))
            part: list[Detections] = []
            for m, im in zip(maps, x):
                d = self.decode(m)
                if self.config["repatch"] and len(d):
                    d = self.repatch(im, d)
                if self.config["refine_net"] and len(d):
                    d = self.repatch(im, d, self.refine_net_outputs)
                part.append(d)
            result += self.last_stage(images[k : k + per], part)
        return result

    def last_stage(self, images: np.ndarray, dets: list[Detections]) -> list[Detections]:
        """The ``subpix`` stage on each (H, W) uint8 frame of ``images`` and its detections."""
        stage = self.config["subpix"]
        if stage == "cornersubpix" and self.config["subpix_win"]:
            return [self.subpix(im, d) if len(d) else d for im, d in zip(images, dets)]
        if stage == "saddle":
            return self.saddle(images, dets)
        return list(dets)

    def subpix(self, image: np.ndarray, det: Detections) -> Detections:
        """Positions refined by cornerSubPix from the network's (scores kept; duplicates merged)."""
        from .subpix_refine import refine_in_frame

        xy = refine_in_frame(image, det.xy, int(self.config["subpix_win"]), float(self.config["max_shift"]))
        keep = _greedy_dedup(xy, self.config["dedup_px"])
        return Detections(xy[keep], det.score[keep])

    def saddle(self, images: np.ndarray, dets: Sequence[Detections]) -> list[Detections]:
        """Positions moved to the saddle point of a quadratic fitted around each detection of
        each (H, W) uint8 frame of ``images`` (scores kept; duplicates merged).

        :func:`~markerbench.toolkit.saddle.saddle_refine_points` on every frame, in one
        vectorised call for the batch (each frame is smoothed once and on its own, so a
        frame's result does not depend on the rest of the batch). A fit that does not end
        on a converged saddle, or that would move farther than ``max_shift``, keeps the
        network's point.
        """
        counts = [len(d) for d in dets]
        if not sum(counts):
            return list(dets)
        c = self.config
        seeds = np.concatenate([d.xy for d in dets])
        index = np.repeat(np.arange(len(dets)), counts)
        fit = saddle_refine(np.asarray(images), seeds, image_index=index, sigma=float(c["saddle_sigma"]),
                            half_window=int(c["saddle_half_window"]), window_sigma=float(c["saddle_window_sigma"]),
                            max_shift=float(c["max_shift"]))
        xy = np.where(fit.ok[:, None], fit.xy, seeds)
        out: list[Detections] = []
        lo = 0
        for d, n in zip(dets, counts):
            mine = xy[lo : lo + n]
            lo += n
            keep = _greedy_dedup(mine, c["dedup_px"])
            out.append(Detections(mine[keep], d.score[keep]) if n else d)
        return out

    def refine_net_outputs(self, crops: np.ndarray) -> np.ndarray:
        """``refine_net``'s patch model on (N, 1, 24, 24) crops in [0, 1] -> (N, C) outputs."""
        name = str(self.config["refine_net"])
        key = (name, getattr(self, "threads", None))
        if getattr(self, "_refine_key", None) != key:
            from .onnx_detector import make_session

            path = onnx_path(name, MODELS_DIR)
            if not path.exists():
                raise ValueError(f"{self.name}: refine_net={name!r}: no such shipped patch model ({path} is missing)")
            self._refine_session, self._refine_key = make_session(path, getattr(self, "threads", None)), key
        sess = self._refine_session
        return np.asarray(sess.run(None, {sess.get_inputs()[0].name: crops})[0])

    def repatch(self, image: np.ndarray, det: Detections,
                net: Callable[[np.ndarray], np.ndarray] | None = None) -> Detections:
        """Positions from a patch network (``net``; default this detector's own) on the 24x24
        crop centred on each detection (scores kept)."""
        net = net or self.run_map
        h, w = image.shape
        x0 = np.clip(np.rint(det.xy[:, 0] - (PATCH - 1) / 2.0), 0, w - PATCH).astype(np.int64)
        y0 = np.clip(np.rint(det.xy[:, 1] - (PATCH - 1) / 2.0), 0, h - PATCH).astype(np.int64)
        views = np.lib.stride_tricks.sliding_window_view(image, (PATCH, PATCH))
        crops = np.ascontiguousarray(views[y0, x0], dtype=np.float32)[:, None]
        out = np.concatenate([net(crops[k : k + 256]) for k in range(0, len(crops), 256)])
        out = out.reshape(len(crops), -1)[:, :2].astype(np.float64)
        xy = out * PATCH - 0.5 + np.stack([x0, y0], axis=1)
        xy = np.where(np.isfinite(xy), xy, det.xy)
        keep = _greedy_dedup(xy, self.config["dedup_px"])
        return Detections(xy[keep], det.score[keep])


def frame_detector_class(name: str, models_dir: Path | None = None) -> type[OnnxFrameDetector]:
    """The Detector class for whole-frame detector ``name`` (its model file need not exist yet)."""
    spec = FRAME_SPECS[name]
    path = onnx_path(spec.model, models_dir)
    stride = spec.stride
    if stride is None:
        stride = int(read_frame_manifest(spec, models_dir).get("stride") or 0) or None
    if stride is None:
        raise FileNotFoundError(f"{manifest_path(spec.model, models_dir)} does not give the map stride")
    desc = spec.description
    own = dict(spec.defaults)
    options = {k: (replace(o, default=own[k]) if k in own else o) for k, o in FRAME_OPTIONS.items()}
    attrs = {
        "options": options,
        "name": name,
        "description": desc,
        "modes": frozenset({"frame"}),
        "stride": int(stride),
        "model_path": path,
        "spec": spec,
        "position_tolerance_px": 1.0,
        "__doc__": f"{desc}. Model file: {path.name}, map stride {stride} px.",
        "__module__": __name__,
    }
    cls_name = "".join(p.capitalize() for p in name.split("-")) + "Detector"
    return type(cls_name, (OnnxFrameDetector,), attrs)


def shipped_frame_detectors(models_dir: Path | None = None) -> list[type[OnnxFrameDetector]]:
    """One class per whole-frame detector whose model file (and, if needed, manifest) is present."""
    out = []
    for name, spec in FRAME_SPECS.items():
        if not onnx_path(spec.model, models_dir or MODELS_DIR).exists():
            continue
        try:
            out.append(frame_detector_class(name, models_dir))
        except FileNotFoundError:
            continue
    return out
