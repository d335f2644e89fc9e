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


def trajectory_plot(path: Path, pose_csv: Path, title: str) -> Path | None:
    """Estimated against true store translation and rotation per frame."""
    import cv2
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    with pose_csv.open() as f:
        rows = [r for r in csv.DictReader(f) if r["body"] == "store"]
    if not rows:
        return None
    frame = np.array([int(r["frame"]) for r in rows])
    est_t = np.array([[float(r[f"tvec_{a}"]) for a in "xyz"] for r in rows])
    has_true = rows[0]["true_tvec_x"] != ""
    fig = Figure(figsize=(15, 5.5))
    FigureCanvasAgg(fig)
    ax_t, ax_r, ax_e = fig.subplots(1, 3)

    def euler(rvecs: np.ndarray) -> np.ndarray:
        out = []
        for rv in rvecs:
            r, _ = cv2.Rodrigues(rv)
            angles = cv2.RQDecomp3x3(r)[0]
            out.append(angles)
        return np.array(out)

    est_r = euler(np.array([[float(r[f"rvec_{a}"]) for a in "xyz"] for r in rows]))
    for j, axis in enumerate("xyz"):
        line = ax_t.plot(frame, est_t[:, j] * 1000, label=f"t{axis} estimated")[0]
        ax_r.plot(frame, est_r[:, j], color=line.get_color(), label=f"angle {axis} estimated")
    if has_true:
        true_t = np.array([[float(r[f"true_tvec_{a}"]) for a in "xyz"] for r in rows])
        true_r = euler(np.array([[float(r[f"true_rvec_{a}"]) for a in "xyz"] for r in rows]))
        for j, axis in enumerate("xyz"):
            ax_t.plot(frame, true_t[:, j] * 1000, "k--", linewidth=0.8, label="truth" if j == 0 else None)
            ax_r.plot(frame, true_r[:, j], "k--", linewidth=0.8, label="truth" if j == 0 else None)
        from markerbench.workflows.tracking.pose import rotation_error_deg

        est_rv = np.array([[float(r[f"rvec_{a}"]) for a in "xyz"] for r in rows])
        true_rv = np.array([[float(r[f"true_rvec_{a}"]) for a in "xyz"] for r in rows])
        ax_e.plot(frame, np.linalg.norm(est_t - true_t, axis=1) * 1000, label="translation error (mm)")
        ax_e2 = ax_e.twinx()
        ax_e2.plot(frame, [rotation_error_deg(a, b) for a, b in zip(est_rv, true_rv)], color="tab:red",
                   linewidth=0.9, label="rotation error (deg)")
        ax_e2.set_ylabel("rotation error (deg)", color="tab:red")
    ax_e.set(xlabel="frame", ylabel="translation error (mm)", title="Pose error per frame")
    ax_t.set(xlabel="frame", ylabel="camera-from-store translation (mm)", title="Store translation")
    ax_r.set(xlabel="frame", ylabel="camera-from-store rotation, RQ Euler angles (deg)", title="Store rotation")
    for ax in (ax_t, ax_r, ax_e):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(title)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, metadata={"Software": None})
    return atomic_write_bytes(path, buf.getvalue())


COLUMNS = [("detector", "Detector", "{}"), ("frames", "Frames", "{:d}"), ("f1_per_frame_mean", "F1/frame", "{:.3f}"),
           ("precision", "Precision", "{:.3f}"), ("recall", "Recall", "{:.3f}"), ("mota", "MOTA", "{:.3f}"),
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
             f"{cfg['compare_frames']} frames.", ""]
    present = [c for c in COLUMNS if any(r.get(c[0]) is not None for r in rows)]
    lines.append("| " + " | ".join(h for _, h, _ in present) + " |")
    lines.append("|" + "|".join("---" if k == "detector" else "---:" for k, _, _ in present) + "|")
    for r in rows:
        lines.append("| " + " | ".join(_cell(r, k, f) for k, _, f in present) + " |")
    lines.append("")
    for r in rows:
        lines.append(f"- {r['detector']}: threshold {r.get('threshold')} ({r.get('threshold_from')}); outputs: "
                     + ", ".join(r.get("outputs", [])))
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
