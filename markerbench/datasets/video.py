"""``video:FILE``: a video read frame by frame through ``cv2.VideoCapture`` (frame mode).

Annotations: a CSV with header ``frame,x,y`` or ``frame,x,y,id`` (``frame`` a 0-based
frame index), one row per marker centre, beside the video as ``<stem>.csv`` or
``<name>.csv`` (``clip.csv`` or ``clip.avi.csv``; both present is an error), or named by
the option ``annotations=FILE``. A row ``frame,,`` lists a frame with no markers (a
negative). Frames without rows are unannotated and left out, unless
``unannotated=negative``: then every frame of the video is a sample and frames without
rows have no markers. Same coordinate rules (``origin``) and id rule as folder datasets.

Metadata (optional): ``<stem>.dataset.json`` beside the video, or a ``dataset.json`` in
the same directory whose ``"video"`` is this file's name.

Frames are decoded in order (``grab()`` over the frames not wanted, never seeking, so the
bytes are the same on every read), converted to grey with ``cv2.cvtColor``, and only one
chunk is held at a time. 16-bit grey video (e.g. FFV1 ``gray16le`` from a 12-bit camera)
is read unconverted through FFmpeg (``CAP_PROP_CONVERT_RGB`` off) when the first frame
shows it is one, and scaled by the bit-depth rule of :mod:`markerbench.datasets.user`
(``-D bit_depth=12``); any other video is decoded to 8 bits by OpenCV as usual. Unlike
folders, frames are not checked one by one for values above the bit depth.

Splits are contiguous in frame order (tracking needs neighbours): with
``split_fractions`` train,tune,test (default 0,1,3) the first part of the annotated
frames is train, the next tune (by default the first 25 %), the rest test.
Validation: a row repeating another exactly (same frame, x, y and id) skips its frame
(strict: stops); the frame count (``CAP_PROP_FRAME_COUNT``; counted by decoding when the
container does not say), frame indices in range, points inside the frame, and the last
annotated frame readable. ``fingerprint``: SHA-256 over the annotation file, the video's
size and its first and last MiB.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Any, ClassVar, Iterator, Sequence

import numpy as np

from markerbench.dataset import Chunk
from markerbench.errors import DatasetError
from markerbench.options import Option
from markerbench.datasets.user import (MAX_CHUNK_BYTES, METADATA_FILE, UserDataset, annotation_rows, cell_text,
                                       common_options, grey_pixels, load_metadata, parse_integer, parse_number,
                                       sha256_file)

FINGERPRINT_BYTES = 2**20


def grey_frame(frame: np.ndarray) -> np.ndarray:
    """A decoded frame as 2-D grey in its own depth (uint8 or uint16); DatasetError why not."""
    try:
        return grey_pixels(frame)
    except ValueError as exc:
        raise DatasetError(f"video frames: {exc}") from None


class VideoDataset(UserDataset):
    """A video file with a frame,x,y[,id] CSV of marker centres."""

    name: ClassVar[str] = "video"
    kind: ClassVar[str] = "video"
    description: ClassVar[str] = "your video + a frame,x,y[,id] CSV beside it: --dataset video:FILE"
    split_default: ClassVar[str] = "0,1,3"
    options: ClassVar[dict[str, Option]] = {
        "path": Option("", "the video file (given by --dataset video:FILE)", type=str),
        **common_options("0,1,3"),
        "unannotated": Option("skip", "frames without annotation rows: skip them, or treat them as negatives "
                              "(no markers)", type=str, choices=("skip", "negative")),
    }

    #: Whether frames are read unconverted (16-bit grey video); set by _load.
    _raw16 = False
    #: Frames are not decoded one by one at load, so values above the bit depth are not counted.
    checks_clipping: ClassVar[bool] = False

    def __repr__(self) -> str:
        return f"VideoDataset({str(self.path)!r}, {len(self._keys)} frames)"

    def _open(self) -> Any:
        """A capture as this dataset reads frames (unconverted for 16-bit grey video)."""
        if not self._raw16:
            return self._open_default()
        cap = self._open_raw()
        if cap is None or not cap.isOpened():
            if cap is not None:
                cap.release()
            raise DatasetError(f"dataset {self.name}: OpenCV's FFmpeg backend cannot open {self.path} any more "
                               "(it read it as 16-bit grey when the dataset was built)")
        return cap

    def _open_raw(self) -> Any:
        """A capture through FFmpeg with OpenCV's conversion to 8-bit BGR turned off, or None."""
        import cv2

        logging = getattr(getattr(cv2, "utils", None), "logging", None)
        level = logging.getLogLevel() if logging is not None else None
        try:
            if logging is not None:  # OpenCV warns on every such open that the format is "at your own risk"
                logging.setLogLevel(logging.LOG_LEVEL_ERROR)
            return cv2.VideoCapture(str(self.path), cv2.CAP_FFMPEG, [cv2.CAP_PROP_CONVERT_RGB, 0])
        except cv2.error:
            return None
        finally:
            if logging is not None and level is not None:
                logging.setLogLevel(level)

    def _is_16bit_grey(self, shape: tuple[int, int]) -> bool:
        """Whether FFmpeg decodes this video to 16-bit grey frames of ``shape`` when left unconverted."""
        cap = self._open_raw()
        if cap is None:
            return False
        try:
            ok, frame = cap.read() if cap.isOpened() else (False, None)
        finally:
            cap.release()
        return bool(ok) and frame is not None and frame.dtype == np.uint16 and frame.shape == shape

    def _open_default(self) -> Any:
        import cv2

        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            cap.release()
            raise DatasetError(f"dataset {self.name}: OpenCV cannot open the video {self.path} (not a video, or no "
                               "backend for its codec in this OpenCV build; cv2.getBuildInformation() lists them)")
        return cap

    def _load(self) -> None:
        import cv2

        video = self.path
        if not video.exists():
            raise DatasetError(f"dataset {self.name}: video file {video} does not exist")
        if not video.is_file():
            raise DatasetError(f"dataset {self.name}: {video} is not a file (video: takes a video file; for a "
                               "directory of images use folder:DIR)")
        self.metadata = self._find_metadata(video)
        ann = self._annotation_file(video)
        self.annotation_file = ann
        cap = self._open_default()
        try:
            ok, first = cap.read()
            if not ok or first is None:
                raise DatasetError(f"dataset {self.name}: {video}: OpenCV opened the video but cannot decode its "
                                   "first frame")
            grey = grey_frame(first)
            h, w = grey.shape
            count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
            self.fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
            if count <= 0:  # the container does not say: count by decoding (no pixels kept)
                count = 1
                while cap.grab():
                    count += 1
        finally:
            cap.release()
        self.frame_count, self.frame_size = count, (w, h)
        self.image_shape = (h, w)
        # OpenCV's default decoding makes 8-bit BGR of everything; only a look at the
        # unconverted first frame tells a 16-bit grey stream.
        self._raw16 = grey.dtype == np.uint8 and self._is_16bit_grey((h, w))
        rows, has_ids = self._parse_csv(ann, count, (w, h))
        frames = sorted(rows)
        if self.config["unannotated"] == "negative":
            frames = [f for f in range(count) if f not in self._bad_frames]
        if frames:
            frames = self._check_last_frame(frames, rows)
        ids: list[np.ndarray] = []
        for f in frames:
            pts, frame_ids = rows.get(f, ([], []))
            self._keys.append(str(f))
            self._points.append(np.array(pts, dtype=np.float64).reshape(-1, 2))
            ids.append(np.array([-1 if i is None else i for i in frame_ids], dtype=np.int64))
            self._meta.append({"frame": int(f), "time_s": f / self.fps if self.fps > 0 else math.nan})
        self._ids = ids if has_ids else None
        self.frames = [int(k) for k in self._keys]
        self._depth_counts[16 if self._raw16 or grey.dtype == np.uint16 else 8] = len(self.frames)
        digest = hashlib.sha256(ann.read_bytes())
        digest.update(sha256_file(video, FINGERPRINT_BYTES).encode())
        self.fingerprint = digest.hexdigest()

    def _find_metadata(self, video: Path) -> dict[str, Any]:
        own = video.with_name(video.stem + ".dataset.json")
        if own.is_file():
            return load_metadata(own)
        shared = video.parent / METADATA_FILE
        if shared.is_file():
            meta = load_metadata(shared)
            if meta.get("video") == video.name:
                return meta
        return {}

    def _annotation_file(self, video: Path) -> Path:
        chosen = self.config["annotations"] or self.metadata.get("annotations") or ""
        if chosen:
            path = Path(chosen).expanduser()
            path = path if path.is_absolute() else video.parent / path
            if not path.is_file():
                raise DatasetError(f"dataset {self.name}: annotation file {path} does not exist")
            return path
        candidates = [video.with_suffix(".csv"), video.with_name(video.name + ".csv")]
        found = [p for p in dict.fromkeys(candidates) if p.is_file()]
        if not found:
            raise DatasetError(f"dataset {self.name}: no annotations for {video}: expected {candidates[0].name} or "
                               f"{candidates[1].name} beside it (header frame,x,y[,id]) or the option "
                               "annotations=FILE")
        if len(found) > 1:
            raise DatasetError(f"dataset {self.name}: both {found[0].name} and {found[1].name} are beside {video}; "
                               "choose one with the option annotations=FILE")
        return found[0]

    def _parse_csv(self, path: Path, count: int, size: tuple[int, int]
                   ) -> tuple[dict[int, tuple[list[tuple[float, float]], list[int]]], bool]:
        """{frame: (points, ids)} of the good frames; bad frames are dropped and counted."""
        w, h = size
        shift = self.origin_shift
        # frame -> (points, ids, where of each point, {(x, y, id) or ("negative",): where first given})
        rows: dict[int, tuple[list[tuple[float, float]], list[int | None], list[str], dict]] = {}
        bad: set[int] = set()
        for line, row, pos in annotation_rows(path, "frame", "frame = 0-based index"):
            if not any(c.strip() for c in row):
                continue
            where = f"{path} line {line}"
            frame = self._row(where, row, pos, count, (w, h), shift, rows)
            if isinstance(frame, str):
                self._collector.add(frame)
                key = _frame_of(row, pos)
                if key is not None:
                    bad.add(key)
                else:
                    self.skipped_samples += 1
        has_ids = any(i is not None for _, ids, _, _ in rows.values() for i in ids)
        if has_ids:
            for frame, (_, ids, wheres, _) in rows.items():
                for ident, where in zip(ids, wheres):
                    if ident is None and frame not in bad:
                        self._collector.add(f"{where}: marker without an id, though other markers have ids (give "
                                            "every marker an id, or none); frame skipped")
                        bad.add(frame)
        self.skipped_samples += len(bad)
        out = {f: (pts, ids) for f, (pts, ids, _, _) in rows.items() if f not in bad}
        self._bad_frames = bad
        return out, has_ids  # type: ignore[return-value]

    def _row(self, where: str, row: list[str], pos: dict[str, int], count: int, size: tuple[int, int],
             shift: float, rows: dict) -> int | str:
        """Add one row; its frame, or a message saying what is wrong with it."""
        cells = [c.strip() for c in row]
        if len(cells) != len(pos):
            return (f"{where}: expected {len(pos)} columns ({','.join(sorted(pos, key=pos.get))}), got "
                    f"{len(cells)}: {cell_text(','.join(row), 80)}; frame skipped")
        frame = parse_integer("frame", cells[pos["frame"]])
        if isinstance(frame, str):
            return f"{where}: {frame} (the frame column holds 0-based frame indices)"
        if frame < 0 or frame >= count:
            return (f"{where}: frame {frame} is out of range: the video has {count} frames (0..{count - 1}); "
                    "frame skipped")
        x, y = cells[pos["x"]], cells[pos["y"]]
        ident = cells[pos["id"]] if "id" in pos else ""
        entry = rows.setdefault(frame, ([], [], [], {}))
        seen: dict[tuple[Any, ...], str] = entry[3]
        if x == "" and y == "":
            if ident:
                return f"{where}: id {cell_text(ident)} given without x,y; frame skipped"
            if ("negative",) in seen:
                return (f"{where}: repeats the row listing frame {frame} without markers of {seen[('negative',)]} "
                        "(duplicate row); frame skipped")
            seen[("negative",)] = where
            return frame
        if x == "" or y == "":
            return f"{where}: {'x' if x == '' else 'y'} is empty but the other is not; frame skipped"
        values = []
        for label, t in (("x", x), ("y", y)):
            v = parse_number(label, t)
            if isinstance(v, str):
                return f"{where}: {v}; frame skipped"
            values.append(v)
        ident_value = None
        if ident:
            parsed = parse_integer("id", ident)
            if isinstance(parsed, str):
                return f"{where}: {parsed}; frame skipped"
            ident_value = parsed
        w, h = size
        sx, sy = values[0] + shift, values[1] + shift
        if not (-0.5 <= sx <= w - 0.5 and -0.5 <= sy <= h - 0.5):
            return (f"{where}: point ({values[0]:g}, {values[1]:g}) is outside the {w}x{h} frame (with "
                    f"origin={self.origin} x must be in [{-0.5 - shift:g}, {w - 0.5 - shift:g}] and y in "
                    f"[{-0.5 - shift:g}, {h - 0.5 - shift:g}]); frame skipped")
        key = (values[0], values[1], ident_value)
        if key in seen:
            what = f"the marker at ({values[0]:g}, {values[1]:g})" + (f" with id {ident_value}"
                                                                        if ident_value is not None else "")
            return f"{where}: repeats {what} of {seen[key]} (duplicate row); frame skipped"
        seen[key] = where
        entry[0].append((sx, sy))
        entry[1].append(ident_value)
        entry[2].append(where)
        return frame

    def _check_last_frame(self, frames: list[int], rows: dict) -> list[int]:
        """Drop frames past the last one OpenCV can actually decode (a container's count can lie)."""
        import cv2

        last = frames[-1]
        cap = self._open()
        try:
            cap.set(cv2.CAP_PROP_POS_FRAMES, last)
            ok, _ = cap.read()
            if ok:
                return frames
            # Find the real end by decoding in order (only on this rare path).
            cap.release()
            cap = self._open()
            n = 0
            while cap.grab():
                n += 1
        finally:
            cap.release()
        gone = [f for f in frames if f >= n]
        for f in gone:
            if f in rows:
                self._collector.add(f"{self.annotation_file}: frame {f} is out of range: OpenCV decodes {n} frames "
                                    f"of {self.path} (the container claims {self.frame_count}); frame skipped")
                self.skipped_samples += 1
        self.frame_count = n
        return [f for f in frames if f < n]

    # -- splits and reading ------------------------------------------------------------------

    def _split_members(self) -> dict[str, list[int]]:
        n = len(self._keys)
        f_train, f_tune, _ = self._fractions
        a = int(math.floor(n * f_train + 0.5))
        b = min(n, a + int(math.floor(n * f_tune + 0.5)))
        return {"train": list(range(0, a)), "tune": list(range(a, b)), "test": list(range(b, n))}

    def _split_rule(self) -> str:
        return (f"contiguous in frame order: train,tune,test = {self.config['split_fractions']} of the "
                f"{'frames' if self.config['unannotated'] == 'negative' else 'annotated frames'}"
                + ("; tune_on_test: tune = test" if self.config["tune_on_test"] else ""))

    def _read(self, members: Sequence[int], input_bit_depth: int = 8) -> list[np.ndarray]:
        wanted = [self.frames[i] for i in members]
        return list(self._decode(wanted, input_bit_depth))

    def _decode(self, wanted: list[int], input_bit_depth: int = 8) -> Iterator[np.ndarray]:
        """The frames ``wanted`` (ascending), decoding in order from the start, as :meth:`pixels` makes them."""
        cap = self._open()
        try:
            pos = 0
            for f in wanted:
                while pos < f:
                    if not cap.grab():
                        raise DatasetError(f"{self.path}: the video ended at frame {pos}, before annotated frame {f}")
                    pos += 1
                ok, frame = cap.read()
                pos += 1
                if not ok or frame is None:
                    raise DatasetError(f"{self.path}: frame {f} could not be decoded")
                yield self.pixels(grey_frame(frame), input_bit_depth)
        finally:
            cap.release()

    def _stream(self, members: list[int], first: int, last: int, size: int,
                input_bit_depth: int = 8) -> Iterator[Chunk]:
        """One capture for the whole stream: chunk after chunk without re-decoding from the start."""
        pixel_bytes = max(1, self._pixels_per_sample()) * (input_bit_depth // 8)
        size = max(1, min(size, MAX_CHUNK_BYTES // pixel_bytes))
        wanted = members[first:last]
        frames = self._decode([self.frames[i] for i in wanted], input_bit_depth)
        try:
            for lo in range(first, last, size):
                hi = min(lo + size, last)
                which = members[lo:hi]
                images = [next(frames) for _ in which]
                yield Chunk(index=np.arange(lo, hi, dtype=np.int64), images=np.stack(images),
                            points=[self._points[i] for i in which],
                            ids=None if self._ids is None else [self._ids[i] for i in which],
                            meta={"frame": np.array([self.frames[i] for i in which], dtype=np.int64),
                                  "time_s": np.array([self._meta[i]["time_s"] for i in which], dtype=np.float64)})
        finally:
            frames.close()  # releases the capture even when the reader stops early

    def describe(self) -> dict[str, Any]:
        out = super().describe()
        out["annotation_file"] = (self.annotation_file.name if self.annotation_file.parent == self.path.parent
                                  else str(self.annotation_file))
        out.update({"annotation_format": "csv", "frame_count": int(self.frame_count),
                    "frame_size": f"{self.frame_size[0]}x{self.frame_size[1]}", "video_fps": self.fps,
                    "unannotated": self.config["unannotated"]})
        return out


def _frame_of(row: list[str], pos: dict[str, int]) -> int | None:
    if pos["frame"] >= len(row):
        return None
    frame = parse_integer("frame", row[pos["frame"]].strip())
    return frame if isinstance(frame, int) else None

