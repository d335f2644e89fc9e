"""The predictions cache: each detector's top candidate per sample, written as it streams.

Metrics can be recomputed from these files without running a detector again
(``markerbench report DIR``). Patch files are plain ``.npy`` structured arrays, written
chunk by chunk (memory stays flat) to a uniquely named temporary file and renamed when
complete; frame files are ``.npz``. When a run's rows are done, :func:`seal_caches`
stamps every cache with the run's identity (its run id, file name and sample count):
``.npy`` files get a trailer after the array data, which ``numpy.load`` ignores, and
``.npz`` files an ``identity`` member. :func:`check_cache` refuses a cache that is
missing, truncated, foreign or of another run, in one line naming the file.
"""

from __future__ import annotations

import io
import json
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from markerbench.errors import UsageError
from markerbench.io import atomic_write_bytes, temp_beside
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
        # A unique temporary name: two writers of the same cache never share a file.
        self.fh, self.tmp = temp_beside(self.path)
        self.n = n
        self.written = 0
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


def read_chunks(path: Path, chunk: int = 65536) -> Iterator[PatchPredictions]:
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
        buf = io.BytesIO()
        np.savez(buf, detections=det, truth=true, index=index, has_ids=flags)
        atomic_write_bytes(self.path, buf.getvalue())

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


# ----------------------------------------------------------------------------- identity

PATCH_SUFFIX = ".npy"
FRAME_SUFFIX = ".frames.npz"
#: The end of a sealed ``.npy`` cache: JSON identity, its length (u64 LE), then this magic.
TRAILER_MAGIC = b"MBIDENT1"
_TRAILER = struct.Struct("<Q8s")
_MAX_IDENTITY = 4096
#: The member of a sealed frame cache that holds its identity (JSON in a 0-d unicode array).
IDENTITY_MEMBER = "identity"


def cache_files(pred_dir: Path) -> list[Path]:
    """The complete cache files in ``pred_dir`` (temporary files left out), sorted by name."""
    if not Path(pred_dir).is_dir():
        return []
    return sorted(p for p in Path(pred_dir).iterdir()
                  if p.is_file() and not p.name.startswith(".") and p.name.endswith((PATCH_SUFFIX, FRAME_SUFFIX)))


def seal_caches(pred_dir: Path, run_id: str) -> list[Path]:
    """Stamp every cache in ``pred_dir`` with ``run_id``, its file name and its sample count.

    Called once a run's rows are done, in the run's own (staging) folder, so only a cache
    of a run that got that far carries its identity. Temporary files a killed writer (a
    detector worker stopped mid-split) left behind are removed.
    """
    if Path(pred_dir).is_dir():
        for tmp in Path(pred_dir).glob(".*.tmp"):
            tmp.unlink(missing_ok=True)
    sealed = []
    for path in cache_files(pred_dir):
        if path.name.endswith(FRAME_SUFFIX):
            _seal_frames(path, run_id)
        else:
            _seal_patch(path, run_id)
        sealed.append(path)
    return sealed


def _identity(path: Path, run_id: str, n: int) -> dict[str, Any]:
    return {"run_id": run_id, "file": path.name, "n": int(n)}


def _npy_layout(fh: Any) -> tuple[tuple[int, ...], np.dtype, int]:
    """(shape, dtype, data offset) from an open .npy file's header."""
    version = np.lib.format.read_magic(fh)
    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    shape, fortran, dtype = read(fh)
    if fortran:
        raise ValueError("Fortran-ordered array")
    return tuple(shape), dtype, fh.tell()


def _seal_patch(path: Path, run_id: str) -> None:
    with open(path, "r+b") as fh:
        shape, dtype, offset = _npy_layout(fh)
        end = offset + int(np.prod(shape)) * dtype.itemsize
        fh.truncate(end)  # sealing twice replaces the identity
        fh.seek(end)
        meta = json.dumps(_identity(path, run_id, shape[0] if shape else 0), separators=(",", ":")).encode()
        fh.write(meta + _TRAILER.pack(len(meta), TRAILER_MAGIC))
        fh.flush()
        os.fsync(fh.fileno())


def _seal_frames(path: Path, run_id: str) -> None:
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != IDENTITY_MEMBER}
    meta = json.dumps(_identity(path, run_id, len(arrays["index"])), separators=(",", ":"))
    buf = io.BytesIO()
    np.savez(buf, **arrays, **{IDENTITY_MEMBER: np.array(meta)})
    atomic_write_bytes(path, buf.getvalue())


def cache_identity(path: Path) -> dict[str, Any] | None:
    """The identity a cache was sealed with; None for an unsealed one. Raises UsageError if it is damaged."""
    path = Path(path)
    if path.name.endswith(FRAME_SUFFIX):
        return _frame_identity(path)[0]
    return _patch_identity(path)[0]


def _bad(path: Path, problem: str) -> UsageError:
    return UsageError(f"{path}: {problem}")


def _patch_identity(path: Path) -> tuple[dict[str, Any] | None, int]:
    """(identity or None, records) of a .npy cache, with its structure and size checked."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            try:
                shape, dtype, offset = _npy_layout(fh)
            except (ValueError, EOFError, SyntaxError) as exc:
                raise _bad(path, f"not a predictions cache (unreadable .npy header: {exc})") from None
            if dtype != PATCH_DTYPE or len(shape) != 1:
                raise _bad(path, f"not a predictions cache (an array of {dtype} {shape}, expected {len(PATCH_DTYPE)} "
                                 "fields per sample)")
            n = shape[0]
            end = offset + n * PATCH_DTYPE.itemsize
            if size < end:
                have = max(0, size - offset) // PATCH_DTYPE.itemsize
                raise _bad(path, f"truncated: {have:,} of its {n:,} samples are there")
            if size == end:
                return None, n
            if size - end < _TRAILER.size:
                raise _bad(path, "damaged: bytes after the samples that are no identity")
            fh.seek(size - _TRAILER.size)
            length, magic = _TRAILER.unpack(fh.read(_TRAILER.size))
            if magic != TRAILER_MAGIC or length > _MAX_IDENTITY or end + length + _TRAILER.size != size:
                raise _bad(path, "damaged: bytes after the samples that are no identity")
            fh.seek(end)
            meta = _parse_identity(path, fh.read(length))
    except OSError as exc:
        raise _bad(path, f"cannot read it ({exc.strerror or exc})") from None
    return meta, n


def _frame_identity(path: Path) -> tuple[dict[str, Any] | None, int]:
    import zipfile

    try:
        with np.load(path, allow_pickle=False) as z:
            missing = {"detections", "truth", "index", "has_ids"} - set(z.files)
            if missing:
                raise _bad(path, f"not a frame predictions cache (no {', '.join(sorted(missing))})")
            n = len(z["index"])
            raw = z[IDENTITY_MEMBER] if IDENTITY_MEMBER in z.files else None
    except UsageError:
        raise
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        raise _bad(path, f"damaged or not a frame predictions cache ({exc})") from None
    if raw is None:
        return None, n
    return _parse_identity(path, str(raw).encode()), n


def _parse_identity(path: Path, raw: bytes) -> dict[str, Any]:
    try:
        meta = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        meta = None
    if not (isinstance(meta, dict) and isinstance(meta.get("run_id"), str) and isinstance(meta.get("n"), int)):
        raise _bad(path, "damaged: its identity is unreadable")
    return meta


def check_cache(path: Path, run_id: str | None, n: int, rerun: str = "rerun `markerbench run`") -> None:
    """Refuse a cache that is not this run's complete cache of ``n`` samples (UsageError naming the file).

    ``run_id``: the id in results.json (None: results.json predates run ids, so no cache
    can be proven to belong to it).
    """
    path = Path(path)
    if not path.is_file():
        raise _bad(path, f"predictions cache missing; {rerun}")
    meta, records = _frame_identity(path) if path.name.endswith(FRAME_SUFFIX) else _patch_identity(path)
    if meta is None:
        raise _bad(path, f"predictions cache without a run identity (from an unfinished run or an older markerbench); "
                         f"{rerun}")
    if run_id is None:
        raise _bad(path.parent.parent / "results.json",
                   f"has no run id, so its predictions cache cannot be matched to it; {rerun}")
    if meta["run_id"] != run_id:
        raise _bad(path, f"predictions cache of another run (run id {meta['run_id'][:12]}, results.json has "
                         f"{run_id[:12]}); {rerun}")
    if meta.get("file") != path.name:
        raise _bad(path, f"predictions cache renamed (it was written as {meta.get('file')!r}); {rerun}")
    if meta["n"] != records or records != n:
        raise _bad(path, f"predictions cache holds {records:,} samples, results.json expects {n:,}; {rerun}")


def cache_path(pred_dir: Path, name: str) -> Path:
    """``pred_dir / name``, refused unless ``name`` is a plain file name that stays inside ``pred_dir``
    (names come from results.json fields, which a damaged or hostile file may set to ``../..``)."""
    bad = (not name or name in (".", "..") or "/" in name or "\\" in name or "\0" in name
           or any(ord(c) < 32 for c in name))
    path = Path(pred_dir) / name
    if not bad:
        root = Path(os.path.realpath(pred_dir))
        real = Path(os.path.realpath(path))
        bad = real.parent != root
    if bad:
        raise _bad(path, "refused: it leads out of the run folder (a name from results.json, or a symbolic link)")
    return path

