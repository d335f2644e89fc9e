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
centre; an image listed without annotations is a negative. Image ids are integers or
strings. JSON problems are named by position (``annotations[3]``), as JSON has no rows.

One file, one entry: ``file`` / ``file_name`` are compared as normalised paths, so
``./a.png``, ``a//b.png`` or ``sub\\a.png`` name the same image as ``a.png``, ``a/b.png``,
``sub/a.png``. An image named with two spellings (or, in COCO, listed twice), a row
or keypoint repeating another of the same image exactly (same x, y and id), and an
image that resolves through a symbolic link outside DIR or to the same file as another
listed image are problems: strict stops, otherwise the images concerned are skipped.

Coordinates: origin at the centre of the top-left pixel by default. COCO tools usually
use the pixel-corner origin (x in [0, W]): give ``origin=corner`` (0.5 is subtracted) or
put ``"origin": "corner"`` in dataset.json. A point must lie in the image:
-0.5 <= x <= W-0.5, -0.5 <= y <= H-0.5 after the shift.

Images are decoded with OpenCV (``cv2.imdecode`` with ``IMREAD_ANYCOLOR |
IMREAD_ANYDEPTH``: colour or grey, 8 or 16 bits, EXIF orientation applied as OpenCV
does), converted to grey with ``cv2.cvtColor`` in their own depth, and 16-bit ones
scaled to 8 bits by the bit-depth rule of :mod:`markerbench.datasets.user`.

Split: ``hash_unit(file) < train`` -> train, ``< train+tune`` -> tune, else test, so
adding images never moves an existing image to another split. ``fingerprint`` is the
SHA-256 over the annotation file and every image's bytes.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path, PurePosixPath
from typing import Any, ClassVar, Sequence

import numpy as np

from markerbench.errors import DatasetError
from markerbench.options import Option
from markerbench.datasets.user import (METADATA_FILE, UserDataset, annotation_rows, cell_text, common_options,
                                       grey_pixels, hash_unit, load_metadata, parse_integer, parse_number, read_json,
                                       to_8bit)

CSV_NAME = "annotations.csv"
JSON_NAME = "annotations.json"
#: Longer file names are refused before any path is made of them (PATH_MAX is 4096 on Linux).
MAX_NAME = 4096
IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm", ".pbm", ".jp2"}


def decode_image(data: bytes) -> np.ndarray:
    """Bytes of an image file -> 2-D grey in the file's own depth (uint8 or uint16); ValueError saying why not."""
    import cv2

    buf = np.frombuffer(data, dtype=np.uint8)
    img = cv2.imdecode(buf, cv2.IMREAD_ANYCOLOR | cv2.IMREAD_ANYDEPTH) if buf.size else None
    if img is None:
        raise ValueError("not an image OpenCV can decode" if buf.size else "empty file")
    return grey_pixels(img)


def decode_grey(data: bytes, bit_depth: int = 16) -> np.ndarray:
    """Bytes of an image file -> 2-D uint8 grey; 16-bit files hold ``bit_depth``-bit values and are scaled."""
    img = decode_image(data)
    return to_8bit(img, 8 if img.dtype == np.uint8 else bit_depth)


def normalised(file: str) -> str | None:
    """A listed file name as the relative POSIX path it names (``./a//b.png`` -> ``a/b.png``,
    backslashes are separators), or None when it is absolute or leaves the folder."""
    text = file.replace("\\", "/")
    p = PurePosixPath(text)
    if p.is_absolute() or ".." in p.parts or (len(text) > 1 and text[1] == ":"):
        return None
    return p.as_posix()


class _Entry:
    """What the annotations say about one image."""

    __slots__ = ("points", "ids", "where", "bad", "size", "listed_at", "seen")

    def __init__(self, listed_at: str) -> None:
        self.points: list[tuple[float, float, str]] = []  # x, y, where (for messages)
        self.ids: list[int | None] = []
        self.bad = False
        self.size: tuple[int, int] | None = None  # (width, height) the annotations claim
        self.listed_at = listed_at
        self.seen: dict[tuple[Any, ...], str] = {}  # (x, y, id) or ("negative",) -> where first given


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
        self._spellings: dict[str, str] = {}  # normalised file name -> its first spelling
        self._variants: set[str] = set()  # other spellings met (reported once each)
        ann = self._annotation_file(root)
        self.annotation_file = ann
        entries = self._parse_json(ann) if ann.suffix.lower() == ".json" else self._parse_csv(ann)
        digest = hashlib.sha256(ann.read_bytes())
        self._check_ids(entries)
        shift = self.origin_shift
        files = self._locate(entries)
        keys, shapes, ids = [], set(), []
        self._files: list[Path] = []  # the resolved file of each sample
        for rel in sorted(entries):
            entry = entries[rel]
            if entry.bad or rel not in files:
                self.skipped_samples += 1
                continue
            loaded = self._load_image(rel, files[rel], entry, shift)
            if loaded is None:
                self.skipped_samples += 1
                continue
            img_bytes, (h, w), pts = loaded
            digest.update(rel.encode() + b"\0" + hashlib.sha256(img_bytes).digest())
            keys.append(rel)
            self._files.append(files[rel])  # read from the checked path, not the name again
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

    def _locate(self, entries: dict[str, _Entry]) -> dict[str, Path]:
        """The file of each listed image that is usable as a file of this folder.

        Refused (a problem each): names that are absolute or leave the folder, files that
        resolve through a symbolic link outside it, and names that resolve to the same file
        as another listed name (a link beside its target: one image, listed twice; all of
        them are left out, as with a file_name listed twice).
        """
        root = self.path  # already resolved
        found: dict[str, Path] = {}
        by_real: dict[Path, list[str]] = {}
        for rel in sorted(entries):
            entry = entries[rel]
            if entry.bad:
                continue
            where = entry.listed_at
            norm = normalised(rel)
            if norm is None:
                self._collector.add(f"{where}: file {rel!r} must be a path relative to {root} inside it; "
                                    "image skipped")
                continue
            path = root / Path(*PurePosixPath(norm).parts)
            try:
                real = path.resolve()
            except (OSError, RuntimeError) as exc:  # a symbolic-link loop
                self._collector.add(f"{where}: image file {rel} cannot be resolved ({exc}); image skipped")
                continue
            if not real.is_relative_to(root):
                self._collector.add(f"{where}: image file {rel} resolves to {real}, outside the dataset folder "
                                    f"{root} (a symbolic link); image skipped")
                continue
            if not real.is_file():
                self._collector.add(f"{where}: image file {rel} not found in {root}; image skipped")
                continue
            found[rel] = real
            by_real.setdefault(real, []).append(rel)
        for real, rels in by_real.items():
            if len(rels) > 1:
                self._collector.add(f"{entries[rels[1]].listed_at}: image file {rels[1]} is the same file as "
                                    f"{rels[0]} ({real.relative_to(root)}); all of "
                                    f"{', '.join(repr(r) for r in rels)} skipped (one image listed twice)")
                for rel in rels:
                    del found[rel]
        return found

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
        if len(file) > MAX_NAME:
            self._collector.add(f"{where}: file name {cell_text(file)} is longer than any path ({MAX_NAME} characters)")
            self.skipped_samples += 1
            return
        entry = self._entry(entries, file, where) if file else None
        if len(cells) != len(pos):
            self._bad(entry, f"{where}: expected {len(pos)} columns ({','.join(sorted(pos, key=pos.get))}), "
                             f"got {len(cells)}: {cell_text(','.join(row), 80)}")
            return
        if entry is None:
            self._collector.add(f"{where}: empty file name")
            self.skipped_samples += 1
            return
        x, y = cells[pos["x"]], cells[pos["y"]]
        ident = cells[pos["id"]] if "id" in pos else ""
        if x == "" and y == "":
            if ident:
                self._bad(entry, f"{where}: id {cell_text(ident)} given without x,y (a row file,, lists an image "
                                 "with no markers)")
                return
            self._add_point(entry, None, None, None, where)
            return
        if x == "" or y == "":
            self._bad(entry, f"{where}: {'x' if x == '' else 'y'} is empty but {'y' if x == '' else 'x'} is not "
                             "(leave both empty to list an image with no markers)")
            return
        values = []
        for label, text in (("x", x), ("y", y)):
            value = parse_number(label, text)
            if isinstance(value, str):
                self._bad(entry, f"{where}: {value}")
                return
            values.append(value)
        ident_value: int | None = None
        if ident:
            parsed = parse_integer("id", ident)
            if isinstance(parsed, str):
                self._bad(entry, f"{where}: {parsed}")
                return
            ident_value = parsed
        self._add_point(entry, values[0], values[1], ident_value, where)

    def _add_point(self, entry: _Entry, x: float | None, y: float | None, ident: int | None, where: str) -> None:
        """Add one marker (x None: the image's "no markers" row); an exact repeat is a problem."""
        key: tuple[Any, ...] = ("negative",) if x is None else (x, y, ident)
        first = entry.seen.get(key)
        if first is not None:
            what = "the row listing the image without markers" if x is None else \
                f"the marker at ({x:g}, {y:g})" + (f" with id {ident}" if ident is not None else "")
            self._bad(entry, f"{where}: repeats {what} of {first} (duplicate row)")
            return
        entry.seen[key] = where
        if x is not None:
            entry.points.append((x, y, where))
            entry.ids.append(ident)

    def _parse_json(self, path: Path) -> dict[str, _Entry]:
        doc = read_json(path)
        if not isinstance(doc, dict) or not isinstance(doc.get("images"), list):
            raise DatasetError(f"{path}: expected COCO keypoints JSON: an object with 'images' [{{id, file_name, "
                               "width, height}] and 'annotations' [{image_id, keypoints: [x, y, v, ...]}]")
        annotations = doc.get("annotations", [])
        if not isinstance(annotations, list):
            raise DatasetError(f"{path}: 'annotations' must be a list")
        entries: dict[str, _Entry] = {}
        by_id: dict[int | str, str] = {}
        first_at: dict[str, tuple[int, str]] = {}  # normalised file name -> (index, file_name as written)
        dup_ids: set[int | str] = set()
        for i, im in enumerate(doc["images"]):
            where = f"{path}: images[{i}]"
            if not isinstance(im, dict) or not isinstance(im.get("file_name"), str) or not im["file_name"].strip():
                self._collector.add(f"{where}: needs a 'file_name' string (and an 'id')")
                self.skipped_samples += 1
                continue
            fn = im["file_name"].strip()
            if len(fn) > MAX_NAME:
                self._collector.add(f"{where}: file_name {cell_text(fn)} is longer than any path ({MAX_NAME} "
                                    "characters)")
                self.skipped_samples += 1
                continue
            if not _is_image_id(im.get("id")):
                got = f", got {_short(im['id'])}" if "id" in im else ""
                self._collector.add(f"{where} ({fn}): needs an 'id' (integer or string){got}")
                self.skipped_samples += 1
                continue
            norm = normalised(fn) or fn
            if norm in first_at:
                j, first_fn = first_at[norm]
                entries[first_fn].bad = True
                spelt = f" ({first_fn!r})" if first_fn != fn else ""
                self._collector.add(f"{where}: file_name {fn!r} is also images[{j}]{spelt}; both skipped "
                                    "(duplicate file names)")
                continue
            first_at[norm] = (i, fn)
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
                                     f"{_short(w)} x {_short(h)}")
                    continue
                entry.size = (int(w), int(h))
        for k, ann in enumerate(annotations):
            where = f"{path}: annotations[{k}]"
            if not isinstance(ann, dict) or "image_id" not in ann:
                self._collector.add(f"{where}: needs an 'image_id' and 'keypoints'")
                continue
            iid = ann["image_id"]
            if not _is_image_id(iid):
                self._collector.add(f"{where}: image_id {_short(iid)} must be an integer or string (the id of an "
                                    "entry in 'images'); annotation skipped")
                continue
            fn = by_id.get(iid)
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
                bad = next(j for j, v in enumerate(kps) if not (isinstance(v, (int, float)) and not isinstance(v, bool)
                                                               and math.isfinite(v)))
                self._bad(entry, f"{where}: 'keypoints' must hold finite numbers, got {_short(kps[bad])} at "
                                 f"keypoints[{bad}]")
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
                self._add_point(entry, float(x), float(y), None if kids is None else int(kids[j]),
                                f"{where} keypoint {j}")
        return entries

    def _entry(self, entries: dict[str, _Entry], file: str, where: str) -> _Entry:
        """The entry of ``file``, keyed by its first spelling; another spelling of the same
        file (``./a.png`` after ``a.png``) gets that entry, skipped with a problem."""
        if file in entries:
            return entries[file]
        norm = normalised(file) or file
        first = self._spellings.get(norm)
        if first is None:
            self._spellings[norm] = file
            entries[file] = _Entry(where)
            return entries[file]
        entry = entries[first]
        if file not in self._variants:  # once per spelling, not once per row
            self._variants.add(file)
            self._bad(entry, f"{where}: {file!r} names the same file as {first!r} ({entry.listed_at}); "
                             "duplicate file (give each image one file name)")
        else:
            entry.bad = True
        return entry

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

    def _load_image(self, rel: str, path: Path, entry: _Entry,
                    shift: float) -> tuple[bytes, tuple[int, int], np.ndarray] | None:
        where = entry.listed_at
        try:
            data = path.read_bytes()
            img = decode_image(data)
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
        self._note_pixels(img, rel)
        return data, (h, w), pts

    @staticmethod
    def _count_unlisted(root: Path, listed: set[str], ann: Path) -> int:
        listed_norm = {normalised(s) for s in listed}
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

    def _read(self, members: Sequence[int], input_bit_depth: int = 8) -> list[np.ndarray]:
        out = []
        for i in members:
            path = self._files[i]
            try:
                out.append(self.pixels(decode_image(path.read_bytes()), input_bit_depth))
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


def _is_image_id(value: Any) -> bool:
    """COCO image ids: integers (not bool) or strings; anything else cannot be matched reliably."""
    return isinstance(value, str) or (isinstance(value, int) and not isinstance(value, bool))


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
