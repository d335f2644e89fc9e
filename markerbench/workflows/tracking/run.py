"""``markerbench.track``: run the tracker over a dataset's frames or a video file.

For each detector: (1) with ground truth, the score threshold is chosen on the tune
split's frames (frame-mode F1), (2) the tracking pass with ROI tracking streams the
frames once, writing tracks and poses as it goes and scoring against the truth, (3) a
second pass without ROI tracking (a full scan every frame) over the first
``compare_frames`` frames gives the throughput without ROI. Frames/s count only the
tracker's own work (detector, association, PnP), not generating or decoding frames.
"""

from __future__ import annotations

import datetime as _dt
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from markerbench import __version__, environment
from markerbench.errors import UsageError
from markerbench.scoring.frame_metrics import FrameMatches, choose_frame_threshold, match_frame
from markerbench.plugins import Registry, get_registry
from markerbench.workflows.tracking.metrics import TrackingScorer
from markerbench.workflows.tracking.tracker import Scene, Tracker, TrackerConfig, scene_from_dataset

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".m4v", ".mpg", ".mpeg", ".webm")


class VideoFrames:
    """Frames of a video file through cv2.VideoCapture, one at a time (no ground truth)."""

    def __init__(self, path: str | Path) -> None:
        import cv2

        self.path = Path(path)
        if not self.path.is_file():
            raise UsageError(f"{self.path}: no such video file")
        cap = cv2.VideoCapture(str(self.path))
        ok = cap.isOpened() and cap.read()[0]
        self.count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if ok else 0
        self.fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        cap.release()
        if not ok:
            raise UsageError(f"{self.path}: OpenCV cannot decode this video")
        self.name = self.path.name

    def frames(self, n: int | None) -> Iterator[tuple[np.ndarray, None, None, dict[str, Any]]]:
        import cv2

        cap = cv2.VideoCapture(str(self.path))
        i = 0
        try:
            while n is None or i < n:
                ok, im = cap.read()
                if not ok:
                    break
                grey = cv2.cvtColor(im, cv2.COLOR_BGR2GRAY) if im.ndim == 3 else im
                yield grey, None, None, {}
                i += 1
        finally:
            cap.release()


def _dataset_frames(ds: Any, split: str, n: int) -> Iterator[tuple[np.ndarray, np.ndarray, Any, dict[str, Any]]]:
    for chunk in ds.iter_chunks(split, n, 8):
        for i in range(len(chunk)):
            s = chunk.sample(i)
            yield s.image, s.points, s.ids, {"index": int(chunk.index[i])}


def _true_poses(ds: Any, split: str, index: int, scene: Scene | None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    if scene is None or not hasattr(ds, "body_pose"):
        return {}
    out = {}
    for body in scene.bodies():
        r, t = ds.body_pose(split, index, body)
        out[body] = (np.asarray(r, np.float64).reshape(3), np.asarray(t, np.float64).reshape(3))
    return out


def tune_threshold(det: Any, ds: Any, n: int, radius: float) -> tuple[float, float]:
    parts = []
    for chunk in ds.iter_chunks("tune", n, 8):
        outs = det.detect_batch(chunk.images)
        for i, d in enumerate(outs):
            parts.append(match_frame(d.xy, d.score, None, chunk.points[i], None, radius))
    return choose_frame_threshold(FrameMatches.concat(parts))


def track(detectors: str | Sequence[str], source: str, out: str | Path | None = None, split: str = "test",
          n: int | None = None, tune_n: int = 10, roi: bool = True, roi_size: int = 64, gate_px: float = 6.0,
          threshold: float | None = None, max_markers: int | None = None, rescan_every: int = 0,
          compare_frames: int = 30, radius: float = 4.0, threads: int | None = None, gif_frames: int = 60,
          progress: bool | None = None, registry: Registry | None = None, seed: int | None = None,
          options: dict[str, dict[str, Any]] | None = None, isolation: Any = None) -> dict[str, Any]:
    """Track markers with each detector over ``source`` (a dataset name or a video file).

    ``isolation``: a ``markerbench.running.isolation.Isolation`` (None: each detector tracks in
    its own worker process, where hanging, leaking, raising anything, exiting or crashing
    makes its row ``status: failed`` with the reason while the other detectors track)."""
    from markerbench.running.isolation import WorkerPool
    import cv2

    registry = registry or get_registry()
    names = [d.strip() for d in (detectors.split(",") if isinstance(detectors, str) else detectors) if d.strip()]
    if not names:
        raise UsageError("no detector given (--detector NAME[,NAME...])")
    video = None
    ds = None
    if Path(source).suffix.lower() in VIDEO_SUFFIXES and not source.startswith(("video:", "folder:")):
        video = VideoFrames(source)
    else:
        ds = registry.build_dataset(source, seed=seed)
        ds.check_split(split)
        if getattr(ds, "mode", "patch") != "frame":
            raise UsageError(f"dataset {source!r} is a {ds.mode}-mode dataset; tracking needs frames")
    if n is None:
        n = (ds.size(split) if ds is not None else None) or (video.count if video else None) or 240
    if threads is not None:
        cv2.setNumThreads(int(threads))
    scene = scene_from_dataset(ds, split) if ds is not None else None
    out_path = Path(out) if out is not None else None
    if out_path is not None:
        out_path.mkdir(parents=True, exist_ok=True)
    rows = []
    options = dict(options or {})
    unknown = sorted(set(options) - set(names))
    if unknown:
        raise UsageError(f"options given for detectors not tracked: {', '.join(unknown)}")
    defaults = ds.detector_options() if ds is not None else {}
    from markerbench.api import _dataset_defaults

    dets = []
    for name in names:
        cls = registry.detector_entry(name).cls
        det = registry.build_detector(name, **{**_dataset_defaults(cls, defaults), **options.get(name, {})})
        if "frame" not in det.modes:
            raise UsageError(f"detector {name!r} has no frame mode; tracking runs frame detectors "
                             f"(e.g. hsmt4ft-frame, shi-tomasi-subpix)")
        dets.append(det)
    if threshold is None and ds is None:
        max_markers = max_markers or 20  # no ground truth: the best-scoring detections per scan
    job = _TrackJob(ds, video, scene, split, n, tune_n, threshold, radius,
                    dict(roi=roi, roi_size=roi_size, gate_px=gate_px, max_markers=max_markers,
                         rescan_every=rescan_every), compare_frames, out_path, gif_frames, progress)
    with WorkerPool(isolation) as pool:
        for det in dets:
            threads_used = threads if threads is not None else cv2.getNumThreads()
            row: dict[str, Any] = {"detector": det.name, "source": source, "split": split if ds is not None else None,
                                   "roi_size": roi_size, "scene": scene is not None, "status": "ok", "error": None}
            row.update(_track_isolated(det, threads_used, job, pool))
            rows.append(row)
    doc = {"markerbench_version": __version__,
           "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
           "environment": environment.collect(threads, [], registry.pm),
           "config": {"detectors": names, "source": source, "split": split, "n": n, "roi": roi, "roi_size": roi_size,
                      "gate_px": gate_px, "radius_px": radius, "threads": threads, "rescan_every": rescan_every,
                      "compare_frames": compare_frames},
           "dataset": ds.describe() if ds is not None else {"video": str(video.path), "frames": video.count},  # type: ignore[union-attr]
           "results": rows}
    if out_path is not None:
        from markerbench.workflows.tracking.outputs import write_outputs

        write_outputs(out_path, doc)
    return doc


@dataclass
class _TrackJob:
    """What every detector's tracking needs (sent to its worker process)."""

    ds: Any
    video: Any
    scene: Scene | None
    split: str
    n: int
    tune_n: int
    threshold: float | None
    radius: float
    tracker: dict[str, Any]  # TrackerConfig keywords but the threshold
    compare_frames: int
    out: Path | None
    gif_frames: int
    progress: bool | None

    def frames(self, n: int) -> Iterator:
        return _dataset_frames(self.ds, self.split, n) if self.ds is not None else self.video.frames(n)

    def budget_frames(self) -> int:
        return self.tune_n + self.n + max(0, self.compare_frames)


def _track_detector(det: Any, job: _TrackJob) -> dict[str, Any]:
    """One detector's threshold (from the tune split), tracking pass and full-scan timing: its row fields."""
    row: dict[str, Any] = {}
    thr = job.threshold
    if thr is None and job.ds is not None:
        thr, row["tune_f1"] = tune_threshold(det, job.ds, job.tune_n, job.radius)
        row["threshold_from"] = f"tune split, {job.tune_n} frames (frame-mode F1)"
    elif thr is None:
        thr = -math.inf
        row["threshold_from"] = f"no ground truth: the {job.tracker['max_markers']} best-scoring detections per scan"
    row["threshold"] = thr if math.isfinite(thr) else None
    cfg = TrackerConfig(threshold=thr, **job.tracker)
    row.update(_tracking_pass(det, cfg, job.scene, job.frames(job.n), job.ds, job.split, job.n, job.radius, job.out,
                              job.gif_frames, job.progress))
    if job.compare_frames > 0:
        full = TrackerConfig(**{**asdict(cfg), "roi": False})
        t = _timing_only(det, full, job.scene, job.frames(min(job.n, job.compare_frames)))
        row["fps_full_scan"] = t["fps"]
        row["fps_full_scan_frames"] = t["frames"]
        if row.get("fps_tracking"):
            row["roi_speedup"] = row["fps_tracking"] / t["fps"] if t["fps"] else None
    return row


def _track_task(job: _TrackJob) -> dict[str, Any]:
    """In the detector's worker process: :func:`_track_detector`."""
    from markerbench.running.isolation import worker_detector

    return _track_detector(worker_detector(), job)


def _track_isolated(det: Any, threads: int, job: _TrackJob, pool: Any) -> dict[str, Any]:
    """``_track_detector`` in ``det``'s worker (or here, isolation off); a failure is the row's status."""
    from markerbench.running.isolation import WorkerFailure, describe_exception

    try:
        worker = pool.worker(det, threads, job)
        if worker is None:
            det.set_threads(threads)
            return _track_detector(det, job)
        return worker.call(_track_task, job, budget=pool.isolation.budget(frames=job.budget_frames()),
                           what=f"tracking ({job.budget_frames()} frames)")
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # a misbehaving detector fails its row; the others still track
        pool.release(det)
        return {"status": "failed", "error": describe_exception(exc),
                "traceback": exc.traceback_text if isinstance(exc, WorkerFailure) else None}


def _bar(total: int, desc: str, enabled: bool | None) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="frame", leave=False, file=sys.stderr,
                disable=None if enabled is None else not enabled)


def _tracking_pass(det: Any, cfg: TrackerConfig, scene: Scene | None, frames: Iterator, ds: Any, split: str, n: int,
                   radius: float, out: Path | None, gif_frames: int, progress: bool | None) -> dict[str, Any]:
    tracker = Tracker(det, cfg, scene)
    scorer = TrackingScorer(radius)
    has_truth = ds is not None
    step_s = detect_s = 0.0
    scans = 0
    track_rows: list[list[Any]] = []
    pose_rows: list[list[Any]] = []
    gif: list[np.ndarray] = []
    gif_every = max(1, n // max(gif_frames, 1))
    alive: set[int] = set()
    lengths: dict[int, int] = {}
    bar = _bar(n, f"track {det.name}", progress)
    try:
        for k, (image, pts, ids, meta) in enumerate(frames):
            o = tracker.step(image)
            step_s += o.step_s
            detect_s += o.detect_s
            scans += o.scanned
            index = meta.get("index", k)
            truth = _true_poses(ds, split, index, scene) if has_truth else {}
            if has_truth:
                scorer.update(o, pts, ids, truth)
            for tid, mid, (x, y), s in zip(o.track_ids, o.marker_ids, o.xy, o.score):
                track_rows.append([index, int(tid), int(mid), f"{x:.4f}", f"{y:.4f}", f"{s:.5g}", int(o.scanned)])
                lengths[int(tid)] = lengths.get(int(tid), 0) + 1
            alive |= {int(t) for t in o.track_ids}
            for body, p in o.poses.items():
                t_true = truth.get(body)
                pose_rows.append([index, body, *np.round(p.rvec, 7), *np.round(p.tvec, 7), p.n_points, p.n_inliers,
                                  round(p.reproj_rms_px, 4),
                                  *(np.round(t_true[0], 7) if t_true else [""] * 3),
                                  *(np.round(t_true[1], 7) if t_true else [""] * 3)])
            if out is not None and k % gif_every == 0 and len(gif) < gif_frames:
                from markerbench.workflows.tracking.outputs import annotate

                gif.append(annotate(image, o, pts))
            bar.update(1)
    finally:
        bar.close()
    res: dict[str, Any] = {"frames": int(tracker.frames), "full_scans": int(scans),
                           "fps_tracking": tracker.frames / step_s if step_s > 0 else None,
                           "detect_share": detect_s / step_s if step_s > 0 else None,
                           "tracks_started": len(alive),
                           "points_per_frame": len(track_rows) / tracker.frames if tracker.frames else None,
                           "track_length_median": float(np.median(list(lengths.values()))) if lengths else None}
    if has_truth:
        res.update(scorer.result())
    if out is not None:
        from markerbench.workflows.tracking.outputs import write_gif, write_rows

        slug = det.name
        write_rows(out / f"tracks_{slug}.csv", ["frame", "track_id", "marker_id", "x", "y", "score", "full_scan"],
                   track_rows)
        write_rows(out / f"pose_{slug}.csv", ["frame", "body", "rvec_x", "rvec_y", "rvec_z", "tvec_x", "tvec_y",
                                              "tvec_z", "n_points", "n_inliers", "reproj_rms_px", "true_rvec_x",
                                              "true_rvec_y", "true_rvec_z", "true_tvec_x", "true_tvec_y",
                                              "true_tvec_z"], pose_rows)
        if gif:
            write_gif(out / f"tracking_{slug}.gif", gif)
        res["outputs"] = [f"tracks_{slug}.csv", f"pose_{slug}.csv"] + ([f"tracking_{slug}.gif"] if gif else [])
    return res


def _timing_only(det: Any, cfg: TrackerConfig, scene: Scene | None, frames: Iterator) -> dict[str, Any]:
    tracker = Tracker(det, cfg, scene)
    total = 0.0
    for image, *_ in frames:
        total += tracker.step(image).step_s
    return {"fps": tracker.frames / total if total > 0 else None, "frames": tracker.frames}
