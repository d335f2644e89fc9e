"""What ``markerbench track`` writes: tracks/pose CSVs, tracking.json/.md, plots, a GIF.

Every file is written atomically (a temporary file renamed into place).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from markerbench.io import atomic_write_bytes, atomic_write_json, atomic_write_text
from markerbench.workflows.tracking.tracker import FrameOutput

GIF_WIDTH = 480


def write_rows(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> Path:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return atomic_write_text(path, buf.getvalue())


def annotate(image: np.ndarray, out: FrameOutput, truth: np.ndarray | None) -> np.ndarray:
    """A small colour frame: truth as grey crosses, tracked markers as green circles with ids."""
    import cv2

    scale = min(1.0, GIF_WIDTH / image.shape[1])
    small = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) if scale < 1 else image
    rgb = cv2.cvtColor(small, cv2.COLOR_GRAY2RGB)
    for x, y in (np.zeros((0, 2)) if truth is None else np.asarray(truth).reshape(-1, 2)):
        c = (int(round((x + 0.5) * scale - 0.5)), int(round((y + 0.5) * scale - 0.5)))
        cv2.drawMarker(rgb, c, (200, 200, 200), cv2.MARKER_CROSS, 8, 1)
    colour = (255, 160, 0) if out.scanned else (0, 220, 0)  # orange on full-scan frames
    for tid, (x, y) in zip(out.track_ids, out.xy):
        c = (int(round((x + 0.5) * scale - 0.5)), int(round((y + 0.5) * scale - 0.5)))
        cv2.circle(rgb, c, 6, colour, 1, cv2.LINE_AA)
        cv2.putText(rgb, str(int(tid)), (c[0] + 6, c[1] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.3, colour, 1, cv2.LINE_AA)
    cv2.putText(rgb, f"frame {out.index}{' scan' if out.scanned else ''}", (4, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                (255, 255, 0), 1, cv2.LINE_AA)
    return rgb


def write_gif(path: Path, frames: Sequence[np.ndarray], fps: float = 10.0) -> Path:
    from PIL import Image  # pillow comes with matplotlib

    imgs = [Image.fromarray(f) for f in frames]
    buf = io.BytesIO()
    imgs[0].save(buf, format="GIF", save_all=True, append_images=imgs[1:], duration=int(1000 / fps), loop=0)
    return atomic_write_bytes(path, buf.getvalue())


def _euler(rvecs: np.ndarray) -> np.ndarray:
    """Rodrigues vectors -> RQ-decomposition Euler angles (deg), one row per frame."""
    import cv2

    return np.array([cv2.RQDecomp3x3(cv2.Rodrigues(rv)[0])[0] for rv in rvecs]).reshape(-1, 3)


def trajectory_figure(rows: Sequence[Mapping[str, str]], title: str) -> Any:
    """Estimated against true store pose per frame: one panel per translation and rotation
    component (each on its own scale, so the motion shows), then the pose errors. A Figure."""
    from markerbench.reporting.plots import figure, styled
    from markerbench.workflows.tracking.pose import rotation_error_deg

    frame = np.array([int(r["frame"]) for r in rows])

    def column(prefix: str) -> np.ndarray:
        return np.array([[float(r[f"{prefix}_{a}"]) for a in "xyz"] for r in rows])

    est_t, est_rv = column("tvec"), column("rvec")
    has_true = bool(rows) and rows[0].get("true_tvec_x", "") != ""
    true_t = column("true_tvec") if has_true else None
    true_rv = column("true_rvec") if has_true else None
    with styled():
        fig = figure(13.0, 9.0)
        axes = fig.subplots(3, 3, sharex=True)
        est_r = _euler(est_rv)
        true_r = _euler(true_rv) if has_true else None
        for j, a in enumerate("xyz"):
            for ax, est, true, what, unit, scale in ((axes[0, j], est_t, true_t, f"t{a}", "mm", 1000.0),
                                                    (axes[1, j], est_r, true_r, f"angle {a}", "deg", 1.0)):
                ax.plot(frame, est[:, j] * scale, color="#1f77b4", linewidth=1.6, label="estimated", zorder=2)
                if true is not None:  # on top, dashed, so that it shows where the estimate follows it closely
                    ax.plot(frame, true[:, j] * scale, color="black", linestyle="--", linewidth=0.9, label="truth",
                            zorder=3)
                ax.set_ylabel(f"{what} ({unit})", fontsize=8)
                ax.set_title(f"store {what}", fontsize=9)
                ax.grid(True, alpha=0.25)
        if has_true:
            axes[2, 0].plot(frame, np.linalg.norm(est_t - true_t, axis=1) * 1000, color="#d62728", linewidth=1.0)
            axes[2, 1].plot(frame, [rotation_error_deg(e, t) for e, t in zip(est_rv, true_rv)], color="#d62728",
                            linewidth=1.0)
        else:
            for ax in axes[2, :2]:
                ax.text(0.5, 0.5, "no truth to compare with", ha="center", va="center", transform=ax.transAxes)
        axes[2, 0].set(title="translation error")
        axes[2, 0].set_ylabel("‖t estimated − t true‖ (mm)", fontsize=8)
        axes[2, 1].set(title="rotation error")
        axes[2, 1].set_ylabel("angle between rotations (deg)", fontsize=8)
        for ax in axes[2, :2]:
            ax.title.set_fontsize(9)
            ax.grid(True, alpha=0.25)
        for ax in axes[2]:
            ax.set_xlabel("frame", fontsize=8)
        key = axes[2, 2]
        key.set_axis_off()  # the legend's cell: one key for every panel
        key.legend(*axes[0, 0].get_legend_handles_labels(), loc="center", fontsize=9, frameon=False,
                   title="camera-from-store pose")
        fig.suptitle(title, fontsize=11)
    return fig


def trajectory_plot(path: Path, pose_csv: Path, title: str) -> Path | None:
    """Write :func:`trajectory_figure` of the store's rows of ``pose_csv`` to ``path`` (None: no store rows)."""
    from markerbench.reporting.plots import render_png

    with pose_csv.open() as f:
        rows = [r for r in csv.DictReader(f) if r["body"] == "store"]
    if not rows:
        return None
    return atomic_write_bytes(path, render_png(trajectory_figure(rows, title)))


COLUMNS = [("detector", "Detector", "{}"), ("frames", "Frames", "{:d}"), ("f1_per_frame_mean", "F1/frame", "{:.3f}"),
           ("precision", "Precision", "{:.3f}"), ("recall", "Recall", "{:.3f}"), ("mota", "MOTA", "{:.3f}"),
           ("idf1", "IDF1", "{:.3f}"), ("motp_px", "MOTP px", "{:.3f}"),
           ("id_switches", "ID sw.", "{:d}"), ("fragmentations", "Frag.", "{:d}"), ("rmse_px", "RMSE px", "{:.3f}"),
           ("pose_store_t_mm_median", "Store t err mm (median)", "{:.1f}"),
           ("pose_store_r_deg_median", "Store rot err deg (median)", "{:.2f}"),
           ("pose_store_frames_solved", "Pose frames", "{}"), ("tracks_started", "Tracks", "{:d}"),
           ("track_length_median", "Track length (median frames)", "{:.0f}"),
           ("points_per_frame", "Points/frame", "{:.1f}"), ("full_scans", "Full scans", "{:d}"),
           ("fps_tracking", "Frames/s (ROI)", "{:,.1f}"), ("fps_full_scan", "Frames/s (full scan)", "{:,.1f}"),
           ("roi_speedup", "ROI speed-up", "{:.1f}x")]


def _cell(row: Mapping[str, Any], key: str, f: str) -> str:
    v = row.get(key)
    if v is None:
        return "—"
    try:
        return f.format(v)
    except (ValueError, TypeError):
        return str(v)


def markdown(doc: Mapping[str, Any]) -> str:
    cfg = doc["config"]
    rows = doc["results"]
    lines = [f"# markerbench tracking — {cfg['source']}", "",
             f"- Created: {doc['created']}; markerbench {doc['markerbench_version']}",
             f"- Frames: {cfg['n']} of split {cfg['split']}; ROI {cfg['roi_size']} px; gate {cfg['gate_px']} px; "
             f"matching radius {cfg['radius_px']} px; threads {doc['environment'].get('threads')}",
             "- Frames/s count the tracker's work only (detector, association, PnP), not frame generation or "
             "decoding; 'full scan' runs the detector on the whole frame every frame over the first "
             f"{cfg['compare_frames']} frames.",
             "- Matching (CLEAR-MOT, as py-motmetrics): a true marker keeps the track it was last matched to while "
             "that track stays within the radius; the rest are paired by a minimum-cost assignment. MOTP is the "
             "mean distance of matched points (px, lower is better); IDF1 scores the best one-to-one assignment of "
             "true markers to tracks over the whole sequence.", ""]
    present = [c for c in COLUMNS if any(r.get(c[0]) is not None for r in rows)]
    lines.append("| " + " | ".join(h for _, h, _ in present) + " |")
    lines.append("|" + "|".join("---" if k == "detector" else "---:" for k, _, _ in present) + "|")
    for r in rows:
        lines.append("| " + " | ".join(_cell(r, k, f) for k, _, f in present) + " |")
    lines.append("")
    for r in rows:
        lines.append(f"- {r['detector']}: threshold {r.get('threshold')} ({r.get('threshold_from')}); outputs: "
                     + ", ".join(r.get("outputs", [])))
        if r.get("true_ids") is False:
            lines.append(f"- {r['detector']}: the truth has no marker ids, so identities are not scored "
                         "(ID switches, fragmentations, MOTA, IDF1: —)")
        if r.get("plot"):
            lines.append(f"\n![trajectory {r['detector']}]({r['plot']})\n")
    return "\n".join(lines) + "\n"


def write_outputs(out: Path, doc: dict[str, Any]) -> None:
    for r in doc["results"]:
        pose_csv = out / f"pose_{r['detector']}.csv"
        if pose_csv.exists():
            p = trajectory_plot(out / f"trajectory_{r['detector']}.png", pose_csv,
                                f"{r['detector']} on {doc['config']['source']}")
            if p is not None:
                r["plot"] = p.name
    atomic_write_json(out / "tracking.json", doc)
    atomic_write_text(out / "tracking.md", markdown(doc))
