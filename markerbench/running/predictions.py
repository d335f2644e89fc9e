"""The predictions cache: each detector's top candidate per sample, written as it streams.

Metrics can be recomputed from these files without running a detector again
(``markerbench report DIR``). Files are plain ``.npy`` structured arrays, written
chunk by chunk (memory stays flat) to a temporary name and renamed when complete.
"""

from __future__ import annotations

import os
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
