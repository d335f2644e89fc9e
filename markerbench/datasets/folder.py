"""``folder:DIR``: a directory of images with their annotated marker centres (frame mode).

Annotations (the first found; option ``annotations=FILE`` or dataset.json's
``"annotations"`` picks another; both default files present is an error):

``annotations.csv``: header ``file,x,y`` or ``file,x,y,id`` (any order, nothing else), one
row per marker centre; ``file`` is relative to DIR (``/`` separators; sub-folders fine,
nothing outside DIR). A row ``file,,`` (x and y empty) lists an image with no markers:
a negative. Only listed images are in the dataset; other images in DIR are ignored
(describe() counts them as ``unlisted_images``). The ``id`` column is optional; when any
row has an id, every marker row must have one (integers).

``annotations.json`` (COCO keypoints): ``images: [{id, file_name, width?, height?}]``,
``annotations: [{image_id, keypoints: [x, y, v, ...], keypoint_ids?: [int, ...]}]``.
Each labelled keypoint (v > 0, COCO's rule; v = 0 entries are ignored) is a marker
centre; an image listed without annotations is a negative. JSON problems are named by
position (``annotations[3]``), as JSON has no rows.

Coordinates: origin at the centre of the top-left pixel by default. COCO tools usually
use the pixel-corner origin (x in [0, W]): give ``origin=corner`` (0.5 is subtracted) or
put ``"origin": "corner"`` in dataset.json. A point must lie in the image:
-0.5 <= x <= W-0.5, -0.5 <= y <= H-0.5 after the shift.

Images are decoded with OpenCV (``cv2.imdecode``, colour or grey, EXIF orientation
applied as OpenCV does) and converted to grey with ``cv2.cvtColor``; 16-bit images are
refused. Split: ``hash_unit(file) < train`` -> train, ``< train+tune`` -> tune, else test,
so adding images never moves an existing image to another split. ``fingerprint`` is the
SHA-256 over the annotation file and every image's bytes.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path, PurePosixPath
from typing import Any, ClassVar, Sequence

import numpy as np

from markerbench.errors import DatasetError
from markerbench.options import Option
from markerbench.datasets.user import METADATA_FILE, UserDataset, annotation_rows, common_options, hash_unit, load_metadata

CSV_NAME = "annotations.csv"
JSON_NAME = "annotations.json"
IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm", ".pbm", ".jp2"}


def decode_grey(data: bytes) -> np.ndarray:
    """Bytes of an image file -> 2-D uint8 grey; ValueError saying why not."""
    import cv2

    buf = np.frombuffer(data, dtype=np.uint8)
    img = cv2.imdecode(buf, cv2.IMREAD_ANYCOLOR | cv2.IMREAD_ANYDEPTH) if buf.size else None
    if img is None:
        raise ValueError("not an image OpenCV can decode" if buf.size else "empty file")
    if img.dtype != np.uint8:
        raise ValueError(f"{img.dtype} pixels; markerbench takes 8-bit images (convert it to 8-bit)")
    if img.ndim == 3:
        code = {3: cv2.COLOR_BGR2GRAY, 4: cv2.COLOR_BGRA2GRAY}.get(img.shape[2])
        img = img[:, :, 0] if code is None else cv2.cvtColor(img, code)
    if img.ndim != 2 or img.size == 0:
        raise ValueError(f"unexpected decoded shape {img.shape}")
    return np.ascontiguousarray(img)


class _Entry:
    """What the annotations say about one image."""

    __slots__ = ("points", "ids", "where", "bad", "size", "listed_at")

    def __init__(self, listed_at: str) -> None:
        self.points: list[tuple[float, float, str]] = []  # x, y, where (for messages)
        self.ids: list[int | None] = []
        self.bad = False
        self.size: tuple[int, int] | None = None  # (width, height) the annotations claim
        self.listed_at = listed_at


class FolderDataset(UserDataset):
    """A directory of images plus annotations.csv or COCO annotations.json."""

    name: ClassVar[str] = "folder"
    kind: ClassVar[str] = "folder"
    description: ClassVar[str] = ("your images + annotations.csv (file,x,y[,id]) or COCO annotations.json: "
                                  "--dataset folder:DIR")
    split_default: ClassVar[str] = "0,1,2"
    options: ClassVar[dict[str, Option]] = {
        "path": Option("", "the directory (given by --dataset folder:DIR)", type=str),
        **common_options("0,1,2"),
    }

    def __repr__(self) -> str:
        return f"FolderDataset({str(self.path)!r}, {len(self._keys)} images)"

    # -- loading ---------------------------------------------------------------------------

    def _load(self) -> None:
        root = self.path
        if not root.exists():
            raise DatasetError(f"dataset {self.name}: directory {root} does not exist")
        if not root.is_dir():
            raise DatasetError(f"dataset {self.name}: {root} is not a directory (folder: takes a directory of "
                               "images; for a video use video:FILE)")
        self.metadata = load_metadata(root / METADATA_FILE)
        ann = self._annotation_file(root)
        self.annotation_file = ann
        entries = self._parse_json(ann) if ann.suffix.lower() == ".json" else self._parse_csv(ann)
        digest = hashlib.sha256(ann.read_bytes())
        self._check_ids(entries)
        shift = self.origin_shift
        keys, shapes, ids = [], set(), []
        for rel in sorted(entries):
            entry = entries[rel]
            if entry.bad:
                self.skipped_samples += 1
                continue
            loaded = self._load_image(rel, entry, shift)
            if loaded is None:
                self.skipped_samples += 1
                continue
            img_bytes, (h, w), pts = loaded
            digest.update(rel.encode() + b"\0" + hashlib.sha256(img_bytes).digest())
            keys.append(rel)
            shapes.add((h, w))
            self._points.append(pts)
            self._meta.append({"file": rel, "width": w, "height": h})
            ids.append(np.array([-1 if i is None else i for i in entry.ids], dtype=np.int64))
        self._keys = keys
        self._ids = ids if self._has_ids else None
        self.image_shape = next(iter(shapes)) if len(shapes) == 1 else None
        self.fingerprint = digest.hexdigest()
        self.unlisted_images = self._count_unlisted(root, set(entries), ann)

    _has_ids = False

    def _annotation_file(self, root: Path) -> Path:
        chosen = self.config["annotations"] or self.metadata.get("annotations") or ""
        if chosen:
            path = Path(chosen).expanduser()
            path = path if path.is_absolute() else root / path
            if not path.is_file():
                raise DatasetError(f"dataset {self.name}: annotation file {path} does not exist")
            return path
        found = [root / n for n in (CSV_NAME, JSON_NAME) if (root / n).is_file()]
        if not found:
            raise DatasetError(f"dataset {self.name}: no annotations in {root}: expected {CSV_NAME} (header "
                               f"file,x,y[,id]) or {JSON_NAME} (COCO keypoints)")
        if len(found) > 1:
            raise DatasetError(f"dataset {self.name}: both {CSV_NAME} and {JSON_NAME} are in {root}; choose one "
                               f"with the option annotations=FILE (-D annotations={CSV_NAME})")
        return found[0]

    def _parse_csv(self, path: Path) -> dict[str, _Entry]:
        entries: dict[str, _Entry] = {}
        for line, row, pos in annotation_rows(path, "file", "one row per marker centre"):
            self._csv_row(path, line, row, pos, entries)
        return entries

    def _csv_row(self, path: Path, line: int, row: list[str], pos: dict[str, int], entries: dict[str, _Entry]) -> None:
        if not any(c.strip() for c in row):
            return
        where = f"{path} line {line}"
        cells = [c.strip() for c in row]
        file = cells[pos["file"]] if pos["file"] < len(cells) else ""
        entry = self._entry(entries, file, where) if file else None
        if len(cells) != len(pos):
            self._bad(entry, f"{where}: expected {len(pos)} columns ({','.join(sorted(pos, key=pos.get))}), "
                             f"got {len(cells)}: {','.join(row)!r}")
            return
        if entry is None:
            self._collector.add(f"{where}: empty file name")
            self.skipped_samples += 1
            return
        x, y = cells[pos["x"]], cells[pos["y"]]
        ident = cells[pos["id"]] if "id" in pos else ""
        if x == "" and y == "":
            if ident:
                self._bad(entry, f"{where}: id {ident!r} given without x,y (a row file,, lists an image with "
                                 "no markers)")
            return
        if x == "" or y == "":
            self._bad(entry, f"{where}: {'x' if x == '' else 'y'} is empty but {'y' if x == '' else 'x'} is not "
                             "(leave both empty to list an image with no markers)")
            return
        values = []
        for label, text in (("x", x), ("y", y)):
            try:
                v = float(text)
            except ValueError:
                self._bad(entry, f"{where}: {label}={text!r} is not a number")
                return
            if not math.isfinite(v):
                self._bad(entry, f"{where}: {label}={text!r} is not a finite number")
                return
            values.append(v)
        ident_value: int | None = None
        if ident:
            try:
                ident_value = int(ident)
            except ValueError:
                self._bad(entry, f"{where}: id={ident!r} is not an integer")
                return
        entry.points.append((values[0], values[1], where))
        entry.ids.append(ident_value)

    def _parse_json(self, path: Path) -> dict[str, _Entry]:
        try:
            doc = json.loads(path.read_text(encoding="utf-8-sig"))
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{path}: line {exc.lineno} column {exc.colno}: invalid JSON: {exc.msg}") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise DatasetError(f"{path}: cannot read: {exc}") from None
        if not isinstance(doc, dict) or not isinstance(doc.get("images"), list):
            raise DatasetError(f"{path}: expected COCO keypoints JSON: an object with 'images' [{{id, file_name, "
                               "width, height}] and 'annotations' [{image_id, keypoints: [x, y, v, ...]}]")
        annotations = doc.get("annotations", [])
        if not isinstance(annotations, list):
            raise DatasetError(f"{path}: 'annotations' must be a list")
        entries: dict[str, _Entry] = {}
        by_id: dict[Any, str] = {}
        first_at: dict[str, int] = {}
        dup_ids: set[Any] = set()
        for i, im in enumerate(doc["images"]):
            where = f"{path}: images[{i}]"
            if not isinstance(im, dict) or not isinstance(im.get("file_name"), str) or not im["file_name"].strip():
                self._collector.add(f"{where}: needs a 'file_name' string (and an 'id')")
                self.skipped_samples += 1
                continue
            fn = im["file_name"].strip()
            if "id" not in im or isinstance(im["id"], (dict, list, bool)) or im["id"] is None:
                self._collector.add(f"{where} ({fn}): needs an 'id' (integer or string)")
                self.skipped_samples += 1
                continue
            if fn in first_at:
                entries[fn].bad = True
                self._collector.add(f"{where}: file_name {fn!r} is also images[{first_at[fn]}]; both skipped "
                                    "(duplicate file names)")
                continue
            first_at[fn] = i
            entry = self._entry(entries, fn, where)
            if im["id"] in by_id:
                dup_ids.add(im["id"])
                entry.bad = True
                entries[by_id[im["id"]]].bad = True
                self._collector.add(f"{where} ({fn}): id {im['id']!r} is also the id of {by_id[im['id']]}; "
                                    "both skipped (duplicate image ids)")
                continue
            by_id[im["id"]] = fn
            w, h = im.get("width"), im.get("height")
            if w is not None or h is not None:
                if not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in (w, h)):
                    self._bad(entry, f"{where} ({fn}): width and height must be positive integers, got "
                                     f"{w!r} x {h!r}")
                    continue
                entry.size = (int(w), int(h))
        for k, ann in enumerate(annotations):
            where = f"{path}: annotations[{k}]"
            if not isinstance(ann, dict) or "image_id" not in ann:
                self._collector.add(f"{where}: needs an 'image_id' and 'keypoints'")
                continue
            iid = ann["image_id"]
            fn = by_id.get(iid) if not isinstance(iid, (dict, list)) else None
            if fn is None:
                if iid not in dup_ids:
                    self._collector.add(f"{where}: image_id {iid!r} is not the id of any entry in 'images'")
                continue
            entry = entries[fn]
            where = f"{where} (image {fn})"
            kps = ann.get("keypoints")
            if not isinstance(kps, list) or len(kps) % 3:
                self._bad(entry, f"{where}: 'keypoints' must be a list [x1, y1, v1, x2, y2, v2, ...] "
                                 f"(a multiple of 3 numbers), got {_short(kps)}")
                continue
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in kps):
                self._bad(entry, f"{where}: 'keypoints' must hold finite numbers, got {_short(kps)}")
                continue
            kids = ann.get("keypoint_ids")
            if kids is not None and (not isinstance(kids, list) or len(kids) != len(kps) // 3
                                     or not all(isinstance(v, int) and not isinstance(v, bool) for v in kids)):
                self._bad(entry, f"{where}: 'keypoint_ids' must be a list of {len(kps) // 3} integers, "
                                 f"got {_short(kids)}")
                continue
            for j in range(len(kps) // 3):
                x, y, v = kps[3 * j : 3 * j + 3]
                if v <= 0:
                    continue  # COCO: v=0 not labelled
                entry.points.append((float(x), float(y), f"{where} keypoint {j}"))
                entry.ids.append(None if kids is None else int(kids[j]))
        return entries

    def _entry(self, entries: dict[str, _Entry], file: str, where: str) -> _Entry:
        if file not in entries:
            entries[file] = _Entry(where)
        return entries[file]

    def _bad(self, entry: _Entry | None, message: str) -> None:
        if entry is None:
            self.skipped_samples += 1
        elif not entry.bad:
            entry.bad = True
        self._collector.add(message + ("; image skipped" if entry is not None else ""))

    def _check_ids(self, entries: dict[str, _Entry]) -> None:
        """With any marker id anywhere, every marker must have one."""
        if not any(i is not None for e in entries.values() for i in e.ids):
            return
        self._has_ids = True
        for rel, e in entries.items():
            for (_, _, where), ident in zip(e.points, e.ids):
                if ident is None and not e.bad:
                    self._bad(e, f"{where}: marker without an id, though other markers have ids (give every "
                                 "marker an id, or none)")

    def _load_image(self, rel: str, entry: _Entry, shift: float) -> tuple[bytes, tuple[int, int], np.ndarray] | None:
        where = entry.listed_at
        p = PurePosixPath(rel.replace("\\", "/"))
        if p.is_absolute() or ".." in p.parts or (len(rel) > 1 and rel[1] == ":"):
            self._collector.add(f"{where}: file {rel!r} must be a path relative to {self.path} inside it; "
                                "image skipped")
            return None
        path = self.path / Path(*p.parts)
        if not path.is_file():
            self._collector.add(f"{where}: image file {rel} not found in {self.path}; image skipped")
            return None
        try:
            data = path.read_bytes()
            img = decode_grey(data)
        except (OSError, ValueError) as exc:
            self._collector.add(f"{path}: cannot read the image ({exc}; listed at {where}); image skipped")
            return None
        h, w = img.shape
        if entry.size is not None and entry.size != (w, h):
            self._collector.add(f"{where}: says {rel} is {entry.size[0]}x{entry.size[1]} (width x height) but the "
                                f"image is {w}x{h}; image skipped")
            return None
        pts = np.array([(x + shift, y + shift) for x, y, _ in entry.points], dtype=np.float64).reshape(-1, 2)
        for (x, y, pwhere), (sx, sy) in zip(entry.points, pts):
            if not (-0.5 <= sx <= w - 0.5 and -0.5 <= sy <= h - 0.5):
                self._collector.add(
                    f"{pwhere}: point ({x:g}, {y:g}) is outside {rel} ({w}x{h}: with origin={self.origin} x must be "
                    f"in [{-0.5 - shift:g}, {w - 0.5 - shift:g}] and y in [{-0.5 - shift:g}, {h - 0.5 - shift:g}])"
                    "; image skipped")
                return None
        return data, (h, w), pts

    @staticmethod
    def _count_unlisted(root: Path, listed: set[str], ann: Path) -> int:
        listed_norm = {s.replace("\\", "/") for s in listed}
        count = 0
        for p in root.rglob("*"):
            if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES and p != ann:
                if p.relative_to(root).as_posix() not in listed_norm:
                    count += 1
        return count

    # -- splits and reading ------------------------------------------------------------------

    def _split_members(self) -> dict[str, list[int]]:
        f_train, f_tune, _ = self._fractions
        out: dict[str, list[int]] = {"train": [], "tune": [], "test": []}
        for i, key in enumerate(self._keys):
            u = hash_unit(key)
            out["train" if u < f_train else "tune" if u < f_train + f_tune else "test"].append(i)
        return out

    def _split_rule(self) -> str:
        return (f"by file name: sha256(file)[:8]/2^64 against train,tune,test = {self.config['split_fractions']}"
                + ("; tune_on_test: tune = test" if self.config["tune_on_test"] else ""))

    def _read(self, members: Sequence[int]) -> list[np.ndarray]:
        out = []
        for i in members:
            rel = self._keys[i]
            path = self.path / Path(*PurePosixPath(rel.replace("\\", "/")).parts)
            try:
                out.append(decode_grey(path.read_bytes()))
            except (OSError, ValueError) as exc:
                raise DatasetError(f"{path}: cannot read the image any more ({exc}); it was readable when the "
                                   "dataset was built") from None
        return out

    def describe(self) -> dict[str, Any]:
        out = super().describe()
        out["annotation_file"] = self.annotation_file.name if self.annotation_file.parent == self.path \
            else str(self.annotation_file)
        out["annotation_format"] = "coco-keypoints" if self.annotation_file.suffix.lower() == ".json" else "csv"
        out["unlisted_images"] = int(self.unlisted_images)
        return out


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
