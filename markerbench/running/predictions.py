"""The predictions cache: each detector's top candidate per sample, written as it streams.

Metrics can be recomputed from these files without running a detector again
(``markerbench report DIR``). Files are plain ``.npy`` structured arrays, written
chunk by chunk (memory stays flat) to a temporary name and renamed when complete.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from markerbench.scoring.metrics import PatchPredictions

PATCH_DTYPE = np.dtype([
    ("index", "<i8"), ("has_gt", "?"), ("gt_x", "<f8"), ("gt_y", "<f8"),
    ("has_pred", "?"), ("x", "<f8"), ("y", "<f8"), ("score", "<f8"),
])


def cache_name(detector: str, dataset: str, split: str) -> str:
    return f"{detector}__{dataset}__{split}.npy"


def to_records(index: np.ndarray, pred: PatchPredictions) -> np.ndarray:
    rec = np.empty(len(index), dtype=PATCH_DTYPE)
    rec["index"] = index
    rec["has_gt"] = pred.has_gt
    rec["gt_x"], rec["gt_y"] = pred.gt_xy[:, 0], pred.gt_xy[:, 1]
    rec["has_pred"] = pred.has_pred
    rec["x"], rec["y"] = pred.pred_xy[:, 0], pred.pred_xy[:, 1]
    rec["score"] = pred.score
    return rec


def from_records(rec: np.ndarray) -> PatchPredictions:
    return PatchPredictions(
        has_gt=np.asarray(rec["has_gt"]),
        gt_xy=np.stack([rec["gt_x"], rec["gt_y"]], axis=1),
        has_pred=np.asarray(rec["has_pred"]),
        pred_xy=np.stack([rec["x"], rec["y"]], axis=1),
        score=np.asarray(rec["score"]),
    )


class PredictionWriter:
    """Append records for a split of known length to ``path`` (renamed into place on close)."""

    def __init__(self, path: Path, n: int) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = self.path.with_name(f".{self.path.name}.tmp")
        self.n = n
        self.written = 0
        self.fh = open(self.tmp, "wb")
        np.lib.format.write_array_header_2_0(self.fh, {"descr": np.lib.format.dtype_to_descr(PATCH_DTYPE),
                                                       "fortran_order": False, "shape": (n,)})

    def write(self, rec: np.ndarray) -> None:
        self.fh.write(rec.astype(PATCH_DTYPE, copy=False).tobytes())
        self.written += len(rec)

    def close(self) -> None:
        self.fh.close()
        if self.written != self.n:
            self.tmp.unlink(missing_ok=True)
            raise RuntimeError(f"{self.path.name}: wrote {self.written} records, expected {self.n}")
        os.replace(self.tmp, self.path)

    def abort(self) -> None:
        self.fh.close()
        self.tmp.unlink(missing_ok=True)


def read_chunks(path: Path, chunk: int = 65536):
    """Yield PatchPredictions of at most ``chunk`` samples from a cache file (memory-mapped)."""
    arr = np.load(path, mmap_mode="r")
    for start in range(0, len(arr), chunk):
        yield from_records(np.array(arr[start : start + chunk]))


# ----------------------------------------------------------------------------- frame mode

FRAME_DET_DTYPE = np.dtype([("frame", "<i8"), ("x", "<f8"), ("y", "<f8"), ("score", "<f8"), ("id", "<i8")])
FRAME_TRUE_DTYPE = np.dtype([("frame", "<i8"), ("x", "<f8"), ("y", "<f8"), ("id", "<i8")])


def frame_cache_name(detector: str, dataset: str, split: str) -> str:
    return f"{detector}__{dataset}__{split}.frames.npz"


@dataclass
class FrameRecord:
    """One frame's detections beside its truth, as cached (ids None where a side has none)."""

    index: int
    pred_xy: np.ndarray  # (K, 2)
    score: np.ndarray  # (K,)
    pred_ids: np.ndarray | None  # (K,) int
    true_xy: np.ndarray  # (M, 2)
    true_ids: np.ndarray | None  # (M,) int


class FrameCacheWriter:
    """Collects a frame split's detections and truth; written atomically on close (frames are few)."""

    def __init__(self, path: Path, n: int) -> None:
        self.path = Path(path)
        self.n = n
        self.frames: list[FrameRecord] = []

    def write(self, rec: FrameRecord) -> None:
        self.frames.append(rec)

    def close(self) -> None:
        if len(self.frames) != self.n:
            raise RuntimeError(f"{self.path.name}: got {len(self.frames)} frames, expected {self.n}")
        det = np.concatenate([_records(FRAME_DET_DTYPE, f.index, f.pred_xy, f.pred_ids, f.score)
                              for f in self.frames]) if self.frames else np.zeros(0, FRAME_DET_DTYPE)
        true = np.concatenate([_records(FRAME_TRUE_DTYPE, f.index, f.true_xy, f.true_ids)
                               for f in self.frames]) if self.frames else np.zeros(0, FRAME_TRUE_DTYPE)
        index = np.array([f.index for f in self.frames], dtype=np.int64)
        flags = np.array([[f.pred_ids is not None, f.true_ids is not None] for f in self.frames],
                         dtype=bool).reshape(-1, 2)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as fh:
            np.savez(fh, detections=det, truth=true, index=index, has_ids=flags)
        os.replace(tmp, self.path)

    def abort(self) -> None:
        self.frames.clear()


def _records(dtype: np.dtype, frame: int, xy: np.ndarray, ids: np.ndarray | None,
             score: np.ndarray | None = None) -> np.ndarray:
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    rec = np.empty(len(xy), dtype=dtype)
    rec["frame"] = frame
    rec["x"], rec["y"] = xy[:, 0], xy[:, 1]
    rec["id"] = -1 if ids is None else np.asarray(ids, dtype=np.int64)
    if score is not None:
        rec["score"] = np.asarray(score, dtype=np.float64)
    return rec


def read_frame_cache(path: Path) -> list[FrameRecord]:
    """The frames of a frame-mode cache file, in their original order."""
    with np.load(path, allow_pickle=False) as z:
        det, true, index, flags = z["detections"], z["truth"], z["index"], z["has_ids"]
    out = []
    d_at = np.searchsorted(det["frame"], index, side="left") if _sorted(det["frame"], index) else None
    for k, (i, (det_ids, true_ids)) in enumerate(zip(index, flags)):
        dm = det["frame"] == i if d_at is None else slice(d_at[k], np.searchsorted(det["frame"], i, side="right"))
        tm = true["frame"] == i
        d, t = det[dm], true[tm]
        out.append(FrameRecord(int(i), np.c_[d["x"], d["y"]], np.asarray(d["score"]),
                               np.asarray(d["id"]) if det_ids else None, np.c_[t["x"], t["y"]],
                               np.asarray(t["id"]) if true_ids else None))
    return out


def _sorted(frames: np.ndarray, index: np.ndarray) -> bool:
    return bool(np.all(np.diff(index) > 0) and np.all(np.diff(frames) >= 0))
