"""The user's own data as frame-mode datasets: ``folder:DIR`` and ``video:FILE``.

Selection: ``--dataset folder:DIR`` (a directory of images with ``annotations.csv`` or
a COCO-keypoints ``annotations.json``; see :mod:`markerbench.folder_dataset`) and
``--dataset video:FILE`` (a video read frame by frame with a ``frame,x,y[,id]`` CSV; see
:mod:`markerbench.video_dataset`). The registry turns the prefix into the dataset
registered as ``folder`` / ``video`` with option ``path``; every other option is given
as usual (``markerbench run -D origin=corner``, ``get_dataset("folder:DIR", strict=True)``).

Every sub-directory of ``datasets/real/`` (``markerbench.paths.data_dir()/real``) whose
``dataset.json`` has a ``name`` is registered as a named dataset of that name and version
(a folder dataset; a video dataset when dataset.json names a ``"video"`` file).

Common to both kinds:

- Coordinates: (x, y) px, origin at the CENTRE of the top-left pixel (DESIGN.md). Option
  ``origin=corner`` says the annotations use the pixel-corner origin (COCO's usual
  convention, x in [0, W]) and subtracts 0.5 from both coordinates. ``origin=auto``
  (the default) takes ``"origin"`` from dataset.json, else ``center``.
- Validation runs once, up front, at construction: headers, rows, files, image decoding,
  points inside the image, sizes. With ``strict=true`` the first problem raises
  DatasetError (the CLI exits 2); otherwise each bad sample is skipped, the messages are
  kept in ``problems`` and describe() records ``skipped_samples`` and the first
  ``PROBLEMS_IN_DESCRIBE`` messages. Problems that make the whole dataset unusable (no
  directory, no annotations, a bad header, invalid JSON) always raise.
- Splits have no generator behind them: folders split by a stable hash of each file name
  (train/tune/test fractions ``split_fractions``, default 0,1,2: a third tune, two thirds
  test, no train), videos contiguously in frame order (default 0,1,3: the first quarter
  of the annotated frames tune, the rest test). The seed does not change a split. When
  the tune or test split comes out empty (one or two images) construction raises
  UsageError suggesting ``tune_on_test=true``, which makes tune the same images as test
  and records ``tune_on_test: true`` so reports flag the threshold as tuned on test.
- ``iter_chunks`` caps ``n`` at the split's size (``size(split)``); a chunk holds at most
  ``MAX_CHUNK_BYTES`` of pixels whatever ``chunk_size`` asks, so memory stays bounded.
- An optional ``dataset.json`` ({name, version, description, licence, source,
  reference: {method, fit_residual_px (a number, or {file: number}), seeded_by}}) is
  carried into describe(). Nothing is written by these datasets.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import re
import warnings
from pathlib import Path
from typing import Any, ClassVar, Iterator, Mapping, Sequence

import numpy as np

from markerbench.dataset import SPLITS, Chunk, Dataset
from markerbench.errors import DatasetError, UsageError
from markerbench.hookspecs import hookimpl
from markerbench.options import Option

#: ``--dataset KIND:PATH`` prefixes and the registered dataset each builds.
USER_PREFIXES = ("folder", "video")
PROBLEMS_IN_DESCRIBE = 20
MAX_CHUNK_BYTES = 256 * 2**20
DEFAULT_CHUNK = 16
METADATA_FILE = "dataset.json"
_NAME_RE = re.compile(r"^[a-z0-9]+(-[a-z0-9]+)*$")
_METADATA_STRINGS = ("name", "version", "description", "licence", "source", "annotations", "video", "origin")


def split_selector(name: str) -> tuple[str | None, str]:
    """``"folder:DIR"`` -> ("folder", "DIR"); any other name -> (None, name)."""
    kind, sep, path = name.partition(":")
    if sep and kind in USER_PREFIXES:
        return kind, path
    return None, name


def common_options(split_default: str) -> dict[str, Option]:
    return {
        "strict": Option(False, "stop at the first problem in the data (else skip bad samples and count them)",
                         type=bool),
        "origin": Option("auto", "annotation origin: center (OpenCV/markerbench: the top-left pixel's centre is "
                         "(0,0)), corner (COCO-style, x in [0,W]: 0.5 is subtracted), auto (dataset.json's "
                         "'origin', else center)", type=str, choices=("auto", "center", "corner")),
        "split_fractions": Option(split_default, "train,tune,test proportions", type=str),
        "tune_on_test": Option(False, "tune the threshold on the test images themselves (for tiny datasets; "
                               "reports flag it)", type=bool),
        "annotations": Option("", "annotation file (default: looked up beside the data)", type=str),
    }


class Problems:
    """Problems met validating a dataset: raised at once when strict, else collected."""

    def __init__(self, strict: bool) -> None:
        self.strict = strict
        self.messages: list[str] = []

    def add(self, message: str) -> None:
        if self.strict:
            raise DatasetError(message + " (strict: stopping at the first problem; without --strict bad samples "
                               "are skipped and counted)")
        self.messages.append(message)


def parse_fractions(owner: str, text: str) -> tuple[float, float, float]:
    parts = [p.strip() for p in str(text).split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) and v >= 0 for v in values) or sum(values) <= 0:
        raise UsageError(f"{owner}: option split_fractions={text!r} must be three non-negative numbers "
                         "train,tune,test with a positive sum, e.g. 0,1,2")
    total = sum(values)
    return values[0] / total, values[1] / total, values[2] / total


def hash_unit(key: str) -> float:
    """A stable number in [0, 1) from a string (the first 8 bytes of its SHA-256)."""
    return int.from_bytes(hashlib.sha256(key.encode("utf-8")).digest()[:8], "big") / 2.0**64


def annotation_rows(path: Path, key: str, hint: str) -> Iterator[tuple[int, list[str], dict[str, int]]]:
    """The rows of an annotation CSV with header ``KEY,x,y[,id]`` (any column order) as
    (line number, cells, column positions); a bad header, non-UTF-8 text or broken CSV
    raises DatasetError naming the file and line."""
    try:
        f = path.open(newline="", encoding="utf-8-sig")
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read: {exc}") from None
    with f:
        reader = csv.reader(f)
        try:
            header = next(reader, None)
            while header is not None and not any(c.strip() for c in header):
                header = next(reader, None)
            cols = [c.strip().lower() for c in header] if header is not None else []
            if header is None or sorted(cols) not in (sorted([key, "x", "y"]), sorted([key, "id", "x", "y"])):
                got = "an empty file" if header is None else repr(",".join(header))
                raise DatasetError(f"{path} line {reader.line_num or 1}: bad header: expected {key},x,y or "
                                   f"{key},x,y,id ({hint}), got {got}")
            pos = {c: cols.index(c) for c in cols}
            for row in reader:
                yield reader.line_num, row, pos
        except UnicodeDecodeError as exc:
            raise DatasetError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
        except csv.Error as exc:
            raise DatasetError(f"{path} line {reader.line_num}: {exc}") from None


def load_metadata(path: Path) -> dict[str, Any]:
    """Read and check a dataset.json; a missing file is an empty dict."""
    if not path.is_file():
        return {}
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: line {exc.lineno} column {exc.colno}: invalid JSON: {exc.msg}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: cannot read: {exc}") from None
    if not isinstance(doc, dict):
        raise DatasetError(f"{path}: expected a JSON object {{name, version, description, licence, source, "
                           f"reference}}, got {type(doc).__name__}")
    if "license" in doc and "licence" not in doc:
        doc["licence"] = doc.pop("license")
    if isinstance(doc.get("version"), (int, float)) and not isinstance(doc.get("version"), bool):
        doc["version"] = str(doc["version"])
    for key in _METADATA_STRINGS:
        if key in doc and not isinstance(doc[key], str):
            raise DatasetError(f"{path}: {key!r} must be a string, got {doc[key]!r}")
    if doc.get("origin") not in (None, "center", "corner"):
        raise DatasetError(f"{path}: 'origin' must be \"center\" or \"corner\", got {doc['origin']!r}")
    ref = doc.get("reference")
    if ref is not None:
        if not isinstance(ref, dict):
            raise DatasetError(f"{path}: 'reference' must be an object {{method, fit_residual_px, seeded_by}}")
        res = ref.get("fit_residual_px")
        if res is not None and not (_is_number(res) or (isinstance(res, dict) and all(map(_is_number, res.values())))):
            raise DatasetError(f"{path}: reference.fit_residual_px must be a number or {{file: number}}, got {res!r}")
    return doc


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def fit_residual_summary(ref: Mapping[str, Any]) -> str | None:
    """'0.12 px' or 'median 0.10 px, max 0.31 px over 12 images' for a reference block."""
    res = ref.get("fit_residual_px")
    if _is_number(res):
        return f"{res:.3g} px"
    if isinstance(res, Mapping) and res:
        vals = np.array([float(v) for v in res.values() if _is_number(v)])
        if vals.size:
            return (f"median {np.median(vals):.3g} px, max {vals.max():.3g} px over {vals.size} "
                    f"image{'s' if vals.size != 1 else ''}")
    return None


class UserDataset(Dataset):
    """Shared machinery of folder and video datasets: options, problems, splits, chunks.

    Subclasses fill ``self._keys`` (a stable name per sample, in order), ``self._points``,
    ``self._ids`` (or None) and ``self._meta`` (per-sample dicts) during ``_load()``, and
    implement ``_split_members`` and ``_read(members)`` (images of those samples, in order).
    """

    mode: ClassVar[str] = "frame"
    version: ClassVar[str] = "1"
    kind: ClassVar[str] = ""
    #: Set on the classes made for datasets/real/: the path the option would give.
    fixed_path: ClassVar[str | None] = None
    split_default: ClassVar[str] = "0,1,2"

    def __init__(self, seed: int | None = None, **options: Any) -> None:
        super().__init__(seed=seed, **options)
        raw = self.fixed_path if self.fixed_path is not None else str(self.config.get("path") or "")
        if not raw:
            raise UsageError(f"dataset {self.name}: no path given; select it as --dataset {self.kind}:PATH "
                             f"(or get_dataset('{self.kind}:PATH'))")
        self.path = Path(raw).expanduser().resolve()
        if "path" in self.config:
            self.config["path"] = str(self.path)  # so a report's options rebuild it from anywhere
        self.problems: list[str] = []
        self._collector = Problems(bool(self.config["strict"]))
        self._fractions = parse_fractions(f"dataset {self.name}", self.config["split_fractions"])
        self._keys: list[str] = []
        self._points: list[np.ndarray] = []
        self._ids: list[np.ndarray] | None = None
        self._meta: list[dict[str, Any]] = []
        self.metadata: dict[str, Any] = {}
        self.skipped_samples = 0
        self.fingerprint = ""
        self._load()
        self.problems = self._collector.messages
        if not self._keys:
            first = f"; first problem: {self.problems[0]}" if self.problems else ""
            raise DatasetError(f"dataset {self.name} ({self.path}): no usable samples "
                               f"({self.skipped_samples} skipped){first}")
        meta_version = self.metadata.get("version")
        if self.fixed_path is None:
            self.version = str(meta_version) if meta_version else "unversioned"  # type: ignore[misc]
        self._splits = self._make_splits()
        self._check_splits()

    # -- what subclasses provide ---------------------------------------------------------

    def _load(self) -> None:
        raise NotImplementedError

    def _split_members(self) -> dict[str, list[int]]:
        raise NotImplementedError

    def _read(self, members: Sequence[int]) -> list[np.ndarray]:
        raise NotImplementedError

    # -- shared --------------------------------------------------------------------------

    @property
    def origin(self) -> str:
        chosen = self.config["origin"]
        return self.metadata.get("origin", "center") if chosen == "auto" else chosen

    @property
    def origin_shift(self) -> float:
        return -0.5 if self.origin == "corner" else 0.0

    def _make_splits(self) -> dict[str, list[int]]:
        splits = self._split_members()
        if self.config["tune_on_test"]:
            test = sorted(splits["tune"] + splits["test"])
            splits = {"train": splits["train"], "tune": list(test), "test": test}
        return splits

    def _check_splits(self) -> None:
        if self.config["tune_on_test"]:
            return
        total = len(self._keys)
        for split, frac in (("tune", self._fractions[1]), ("test", self._fractions[2])):
            if frac > 0 and not self._splits[split]:
                sizes = ", ".join(f"{s} {len(self._splits[s])}" for s in SPLITS)
                raise UsageError(
                    f"dataset {self.name} ({self.path}): the {split} split is empty: {total} usable "
                    f"{self._unit(total)} split by split_fractions={self.config['split_fractions']} gives {sizes}. "
                    "Add more annotated images, or use tune_on_test=true (markerbench run -D tune_on_test=true) "
                    "to choose the threshold on the test images themselves (reports flag it)")

    def _unit(self, n: int) -> str:
        return ("image" if self.kind == "folder" else "frame") + ("" if n == 1 else "s")

    def size(self, split: str) -> int:
        self.check_split(split)
        return len(self._splits[split])

    def iter_chunks(self, split: str, n: int, chunk_size: int | None = None, start: int = 0) -> Iterator[Chunk]:
        """Samples ``start .. start+n-1`` of ``split`` (n capped at the split's size), in chunks."""
        self.check_split(split)
        for label, value, low in (("n", n, 0), ("start", start, 0),
                                  ("chunk_size", DEFAULT_CHUNK if chunk_size is None else chunk_size, 1)):
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < low:
                raise UsageError(f"dataset {self.name}: {label} must be an integer >= {low}, got {value!r}")
        size = DEFAULT_CHUNK if chunk_size is None else int(chunk_size)
        members = self._splits[split]
        first, last = min(int(start), len(members)), min(int(start) + int(n), len(members))
        return self._stream(members, first, last, size)

    def _stream(self, members: list[int], first: int, last: int, size: int) -> Iterator[Chunk]:
        pixels = max(1, self._pixels_per_sample())
        size = max(1, min(size, MAX_CHUNK_BYTES // pixels))
        for lo in range(first, last, size):
            hi = min(lo + size, last)
            which = members[lo:hi]
            images = self._read(which)
            shapes = {im.shape for im in images}
            stacked: Any = np.stack(images) if len(shapes) == 1 else images
            meta_keys = sorted({k for i in which for k in self._meta[i]})
            meta = {k: _column([self._meta[i].get(k) for i in which]) for k in meta_keys}
            yield Chunk(index=np.arange(lo, hi, dtype=np.int64), images=stacked,
                        points=[self._points[i] for i in which],
                        ids=None if self._ids is None else [self._ids[i] for i in which], meta=meta)

    def _pixels_per_sample(self) -> int:
        if self.image_shape is not None:
            return int(self.image_shape[0] * self.image_shape[1])
        return max((int(m.get("width", 0)) * int(m.get("height", 0)) for m in self._meta), default=1)

    def detector_options(self) -> dict[str, dict[str, Any]]:
        """dataset.json's ``detector_options`` ({pattern: {option: value}}); values of
        ``*_file`` options are paths relative to the dataset's folder."""
        raw = self.metadata.get("detector_options") or {}
        if not isinstance(raw, dict):
            raise DatasetError(f"{self.path}: dataset.json 'detector_options' must map detector-name patterns to "
                               "option tables")
        base = self.path if self.path.is_dir() else self.path.parent
        out: dict[str, dict[str, Any]] = {}
        for pattern, opts in raw.items():
            if not isinstance(opts, dict):
                raise DatasetError(f"{self.path}: dataset.json detector_options[{pattern!r}] must be a table")
            out[str(pattern)] = {k: (str(base / v) if k.endswith("_file") and isinstance(v, str) and v else v)
                                 for k, v in opts.items()}
        return out

    def describe(self) -> dict[str, Any]:
        out = super().describe()
        total = sum(len(p) for p in self._points)
        out.update({
            "kind": self.kind,
            "path": str(self.path),
            "fingerprint": self.fingerprint,
            "origin": self.origin,
            "split_rule": self._split_rule(),
            "sizes": {s: len(self._splits[s]) for s in SPLITS},
            "samples": len(self._keys),
            "points": int(total),
            "tune_on_test": bool(self.config["tune_on_test"]),
            "skipped_samples": int(self.skipped_samples),
            "problems_total": len(self.problems),
            "problems": self.problems[:PROBLEMS_IN_DESCRIBE],
        })
        for key in ("description", "licence", "source", "reference"):
            if key in self.metadata:
                out[key] = self.metadata[key]
        if self.metadata.get("name"):
            out["title"] = self.metadata["name"]
        return out

    def _split_rule(self) -> str:
        raise NotImplementedError


def _column(values: list[Any]) -> np.ndarray:
    if all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in values):
        return np.array(values, dtype=np.int64)
    if all(isinstance(v, (int, float, np.number)) and not isinstance(v, bool) for v in values):
        return np.array(values, dtype=np.float64)
    return np.array(values, dtype=object)


def sha256_file(path: Path, limit: int | None = None) -> str:
    """SHA-256 of a file (of its first and last ``limit`` bytes and its size when given)."""
    h = hashlib.sha256()
    size = path.stat().st_size
    with path.open("rb") as f:
        if limit is None or size <= 2 * limit:
            for block in iter(lambda: f.read(2**20), b""):
                h.update(block)
        else:
            h.update(f.read(limit))
            f.seek(size - limit)
            h.update(f.read(limit))
            h.update(str(size).encode())
    return h.hexdigest()


# -- registration --------------------------------------------------------------------------

def real_dataset_classes(root: Path | None = None) -> list[type]:
    """A named dataset class per ``datasets/real/*/dataset.json`` with a ``name``.

    Problems with one directory (bad JSON, no name) are warned about and that directory
    is left out; they never stop the other datasets from registering.
    """
    from markerbench.datasets.folder import FolderDataset
    from markerbench.datasets.video import VideoDataset

    if root is None:
        from markerbench.paths import data_dir

        try:
            root = data_dir() / "real"
        except DatasetError:
            return []
    if not root.is_dir():
        return []
    out: list[type] = []
    for sub in sorted(p for p in root.iterdir() if p.is_dir()):
        meta_path = sub / METADATA_FILE
        if not meta_path.is_file():
            continue
        try:
            meta = load_metadata(meta_path)
        except DatasetError as exc:
            warnings.warn(f"{exc}; dataset in {sub} not registered", stacklevel=2)
            continue
        name = meta.get("name")
        if not name or not _NAME_RE.match(name):
            warnings.warn(f"{meta_path}: 'name' must be lower-case words joined by hyphens (e.g. real-chessboard), "
                          f"got {name!r}; dataset not registered", stacklevel=2)
            continue
        base: type[UserDataset] = VideoDataset if meta.get("video") else FolderDataset
        fixed = sub / meta["video"] if meta.get("video") else sub
        clsname = "Real_" + name.replace("-", "_")
        cls = type(clsname, (base,), {
            "name": name,
            "version": str(meta.get("version") or "1"),
            "description": meta.get("description") or f"real {base.kind} data in {sub.name}/",
            "fixed_path": str(fixed),
            "options": _with_defaults({k: v for k, v in base.options.items() if k != "path"},
                                      meta.get("dataset_options") or {}, meta_path),
            "__module__": __name__,
            "__doc__": f"The committed real dataset {name} ({sub}).",
        })
        globals()[clsname] = cls  # importable by name, so instances pickle
        out.append(cls)
    return out


def _with_defaults(options: dict[str, Option], defaults: dict[str, Any], where: Path) -> dict[str, Option]:
    """The options with dataset.json's ``dataset_options`` as their defaults (e.g. a tiny
    committed set defaulting to tune_on_test=true)."""
    import dataclasses

    out = dict(options)
    for key, value in defaults.items():
        if key not in out:
            warnings.warn(f"{where}: dataset_options.{key} is not an option of this dataset kind; ignored",
                          stacklevel=3)
            continue
        out[key] = dataclasses.replace(out[key], default=value)
    return out


@hookimpl
def register_datasets() -> list[type]:
    from markerbench.datasets.folder import FolderDataset
    from markerbench.datasets.video import VideoDataset

    return [FolderDataset, VideoDataset, *real_dataset_classes()]
