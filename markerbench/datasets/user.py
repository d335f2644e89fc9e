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
- Pixels: 8- to 16-bit grey or colour (colour converted to grey with ``cv2.cvtColor``
  in the file's own depth). Detectors take 8 bits, so a 16-bit file (machine-vision
  cameras store 10 or 12 bits in a 16-bit container) is scaled with the rule
  ``uint8 = min(255, round(v * 255 / (2**N - 1)))``, N the bit depth of its values:
  option ``bit_depth`` (8..16; ``-D bit_depth=12``), else dataset.json's ``"bit_depth"``,
  else 16. 8-bit files are 8-bit whatever the option says. Values above 2**N - 1 are
  clipped to 255 and counted. describe() states the rule, N and where N came from
  (``bit_depth``, and ``pixel_scaling`` when a file is deeper than 8 bits).
  ``iter_chunks(..., input_bit_depth=16)`` yields the unscaled pixels instead (uint16:
  a 16-bit file's own values, an 8-bit file's 0..255), for detectors with
  ``Detector.input_bit_depth = 16``.
- Parsing is defensive: a number that does not fit (``1e400``, a 10,000-digit integer,
  an id outside 64-bit integers), a JSON file nested deeper than ``MAX_JSON_DEPTH``
  levels, a wrongly typed id, a duplicate row and an image file listed twice (also as
  ``./a.png`` beside ``a.png``) are each a problem naming the file and the row or entry;
  image files that resolve (through a symbolic link) outside the dataset's folder are
  refused the same way.
- An optional ``dataset.json`` ({name, version, description, licence, source,
  reference: {method, fit_residual_px (a number, or {file: number}), seeded_by},
  bit_depth}) is carried into describe(). Nothing is written by these datasets.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import json
import math
import re
from pathlib import Path
from typing import Any, ClassVar, Iterator, Mapping, Sequence

import numpy as np

from markerbench.dataset import SPLITS, Chunk, Dataset
from markerbench.errors import DatasetError, UsageError
from markerbench.options import Option

#: ``--dataset KIND:PATH`` prefixes and the registered dataset each builds.
USER_PREFIXES = ("folder", "video")
PROBLEMS_IN_DESCRIBE = 20
MAX_CHUNK_BYTES = 256 * 2**20
DEFAULT_CHUNK = 16
METADATA_FILE = "dataset.json"
_NAME_RE = re.compile(r"^[a-z0-9]+(-[a-z0-9]+)*$")
_METADATA_STRINGS = ("name", "version", "description", "licence", "source", "annotations", "video", "origin")
#: Deeper JSON is refused (COCO needs 4 levels); it also keeps every later walk over
#: the parsed values far from Python's recursion limit.
MAX_JSON_DEPTH = 64
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1
_FLOAT_RE = re.compile(r"^[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z")
_INT_RE = re.compile(r"^[+-]?\d+\Z")
#: ``-D bit_depth=N`` values; 0: from the files (dataset.json's ``bit_depth``, else 16 for 16-bit files).
BIT_DEPTH_CHOICES = (0, *range(8, 17))
SCALING_RULE = "uint8 = min(255, round(v * 255 / (2**N - 1)))"
#: What ``iter_chunks(input_bit_depth=...)`` can deliver.
INPUT_BIT_DEPTHS = (8, 16)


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
        "bit_depth": Option(0, "bits per pixel value in 16-bit files (8..16: e.g. 12 for a 12-bit camera); 0: "
                            "dataset.json's 'bit_depth', else 16. Scaled to 8 bits as "
                            f"{SCALING_RULE}; 8-bit files are always 8-bit", type=int, choices=BIT_DEPTH_CHOICES),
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


def cell_text(text: str, limit: int = 40) -> str:
    """repr() of a CSV cell, cut short: a 10,000-character cell must not make a 10,000-character message."""
    shown = repr(text)
    return shown if len(shown) <= limit else f"{shown[: limit - 12]}...' ({len(text)} characters)"


def parse_number(label: str, text: str) -> float | str:
    """A CSV cell as a finite float, or the problem (``x='abc' is not a number``).

    Plain decimal notation only: ``nan``, ``inf``, ``1_000`` and ``0x10`` are refused;
    a number too large for a float (``1e400``, a 400-digit integer) is not finite.
    """
    if _FLOAT_RE.match(text):
        value = float(text)  # never raises on these; too large gives inf
        if math.isfinite(value):
            return value
        return f"{label}={cell_text(text)} is not a finite number (too large)"
    try:
        value = float(text)
    except ValueError:
        return f"{label}={cell_text(text)} is not a number"
    return f"{label}={cell_text(text)} is not a finite number" if not math.isfinite(value) else \
        f"{label}={cell_text(text)} is not a number"


def parse_integer(label: str, text: str) -> int | str:
    """A CSV cell as an integer that fits in 64 bits, or the problem (``id='1.5' is not an integer``)."""
    digits = text.lstrip("+-")
    if not _INT_RE.match(text):
        return f"{label}={cell_text(text)} is not an integer"
    if len(digits.lstrip("0")) > 19:  # checked before int(): a 10,000-digit string is slow and refused by int()
        return f"{label}={cell_text(text)} is out of range (64-bit integers)"
    value = int(text)
    if not _INT64_MIN <= value <= _INT64_MAX:
        return f"{label}={cell_text(text)} is out of range (64-bit integers)"
    return value


class BadNumber:
    """A JSON number markerbench cannot hold (beyond float or 64-bit integer range, NaN).

    The parser returns it in place of the number, so the check of the entry that holds
    it refuses it (it is neither int nor float) and the message names that entry.
    """

    __slots__ = ("text",)

    def __init__(self, text: str) -> None:
        self.text = text

    def __repr__(self) -> str:
        text = self.text if len(self.text) <= 24 else f"{self.text[:12]}... ({len(self.text)} characters)"
        return f"<out-of-range number {text}>"


def _json_int(text: str) -> int | BadNumber:
    if len(text.lstrip("-").lstrip("0")) > 19:
        return BadNumber(text)
    value = int(text)
    return value if _INT64_MIN <= value <= _INT64_MAX else BadNumber(text)


def _json_float(text: str) -> float | BadNumber:
    value = float(text)
    return value if math.isfinite(value) else BadNumber(text)


def read_json(path: Path) -> Any:
    """Parse a JSON file; DatasetError naming the file and the position when it cannot be used.

    Numbers out of range come back as :class:`BadNumber` (see there); nesting deeper than
    ``MAX_JSON_DEPTH`` is refused with the line and column where it goes too deep.
    """
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: cannot read: {exc}") from None
    try:
        doc = json.loads(text, parse_int=_json_int, parse_float=_json_float, parse_constant=BadNumber)
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: line {exc.lineno} column {exc.colno}: invalid JSON: {exc.msg}") from None
    except RecursionError:  # deeper than the parser goes: say where, if the scan can
        _check_depth(path, text)
        raise DatasetError(f"{path}: JSON nested too deeply for the parser") from None
    _check_depth(path, text)
    return doc


_JSON_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"', re.DOTALL)


def _check_depth(path: Path, text: str) -> None:
    """DatasetError at the first place the nesting of ``text`` exceeds MAX_JSON_DEPTH."""
    if text.count("[") + text.count("{") <= MAX_JSON_DEPTH:
        return  # cannot be deeper than that
    # Blank the strings (same length, so offsets hold): their brackets do not nest.
    data = _JSON_STRING.sub(lambda m: " " * len(m.group()), text).encode("utf-8")
    depth, block = 0, 1 << 20
    for start in range(0, len(data), block):
        b = np.frombuffer(data, dtype=np.uint8, count=min(block, len(data) - start), offset=start)
        step = (b == 0x5B).astype(np.int64) + (b == 0x7B) - (b == 0x5D) - (b == 0x7D)
        level = depth + np.cumsum(step)
        over = np.flatnonzero(level > MAX_JSON_DEPTH)
        if over.size:
            at = start + int(over[0])
            line = data.count(b"\n", 0, at) + 1
            col = at - (data.rfind(b"\n", 0, at) + 1) + 1
            raise DatasetError(f"{path}: line {line} column {col}: JSON nested deeper than {MAX_JSON_DEPTH} "
                               "levels; not an annotation file markerbench reads")
        depth = int(level[-1]) if level.size else depth


# -- pixels ---------------------------------------------------------------------------------------

def grey_pixels(img: np.ndarray) -> np.ndarray:
    """A decoded image or frame as 2-D grey in its own depth (uint8 or uint16); ValueError why not.

    Colour goes through ``cv2.cvtColor`` (BGR/BGRA to grey) in the same depth, so a 16-bit
    colour file keeps its 16 bits until it is scaled.
    """
    import cv2

    if img.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"{img.dtype} pixels; markerbench takes 8- to 16-bit unsigned images (uint8 or uint16)")
    if img.ndim == 3:
        code = {3: cv2.COLOR_BGR2GRAY, 4: cv2.COLOR_BGRA2GRAY}.get(img.shape[2])
        img = img[:, :, 0] if code is None else cv2.cvtColor(img, code)
    if img.ndim != 2 or img.size == 0:
        raise ValueError(f"unexpected decoded shape {img.shape}")
    return np.ascontiguousarray(img)


@functools.cache
def _scale_table(bits: int) -> np.ndarray:
    values = np.arange(2**16, dtype=np.float64)
    # (2**N - 1) and 255 are odd, so v * 255 / (2**N - 1) is never exactly half way: rint is plain rounding.
    table = np.minimum(255.0, np.rint(values * 255.0 / (2**bits - 1))).astype(np.uint8)
    table.setflags(write=False)
    return table


def to_8bit(grey: np.ndarray, bits: int) -> np.ndarray:
    """Scale uint8/uint16 pixels holding ``bits``-bit values to uint8: ``min(255, round(v * 255 / (2**bits - 1)))``."""
    if grey.dtype == np.uint8 and bits == 8:
        return grey
    return _scale_table(int(bits))[grey]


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
    doc = read_json(path)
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
    depth = doc.get("bit_depth")
    if depth is not None and (isinstance(depth, bool) or depth not in BIT_DEPTH_CHOICES[1:]):
        raise DatasetError(f"{path}: 'bit_depth' must be an integer 8..16 (the bits per pixel value of its 16-bit "
                           f"images), got {depth!r}")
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
    #: Whether loading looks at every image's values (folders do; videos are not decoded in full).
    checks_clipping: ClassVar[bool] = True
    #: What ``iter_chunks(input_bit_depth=...)`` accepts: the runner's test for raw pixels.
    input_bit_depths: ClassVar[tuple[int, ...]] = INPUT_BIT_DEPTHS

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
        self._depth_counts = {8: 0, 16: 0}  # samples by file depth
        self._above_bit_depth: list[str] = []  # samples with values above 2**bit_depth - 1 (clipped)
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

    def _read(self, members: Sequence[int], input_bit_depth: int = 8) -> list[np.ndarray]:
        """The images of ``members``, in order, as :meth:`pixels` makes them."""
        raise NotImplementedError

    # -- shared --------------------------------------------------------------------------

    @property
    def bit_depth(self) -> int:
        """Bits per pixel value of this dataset's 16-bit files (its 8-bit files are 8-bit)."""
        return int(self.config["bit_depth"] or self.metadata.get("bit_depth") or 16)

    @property
    def bit_depth_source(self) -> str:
        if self.config["bit_depth"]:
            return "option bit_depth"
        return "dataset.json bit_depth" if self.metadata.get("bit_depth") else "the 16-bit container"

    def bits_of(self, grey: np.ndarray) -> int:
        """The bit depth of one decoded grey image's values."""
        return 8 if grey.dtype == np.uint8 else self.bit_depth

    def pixels(self, grey: np.ndarray, input_bit_depth: int = 8) -> np.ndarray:
        """What a detector taking ``input_bit_depth`` gets of one decoded grey image.

        8: uint8, scaled from deeper files by SCALING_RULE. 16: uint16, unscaled (an 8-bit
        file's values stay 0..255; the file's bit depth is ``bits_of``).
        """
        if input_bit_depth == 16:
            return grey.astype(np.uint16, copy=False)
        return to_8bit(grey, self.bits_of(grey))

    def _note_pixels(self, grey: np.ndarray, name: str) -> None:
        """Count one accepted sample's file depth, and whether scaling will clip it."""
        self._depth_counts[8 if grey.dtype == np.uint8 else 16] += 1
        bits = self.bits_of(grey)
        if grey.dtype == np.uint16 and bits < 16 and int(grey.max()) > 2**bits - 1:
            self._above_bit_depth.append(name)

    def _describe_pixels(self) -> dict[str, Any]:
        bits = self.bit_depth
        out: dict[str, Any] = {
            "bit_depth": {"files_8bit": self._depth_counts[8], "files_16bit": self._depth_counts[16],
                          "bits_in_16bit_files": bits, "from": self.bit_depth_source,
                          "scaling": SCALING_RULE.replace("N", str(bits)) if self._depth_counts[16] else "none",
                          "clipped_samples": len(self._above_bit_depth) if self.checks_clipping else None,
                          "clipped_first": self._above_bit_depth[:PROBLEMS_IN_DESCRIBE]},
        }
        if self._depth_counts[16]:
            n = self._depth_counts[16]
            note = (f"{n} 16-bit {self._unit(n)} holding {bits}-bit values (from {self.bit_depth_source}), scaled "
                    f"to the 8 bits detectors take: {SCALING_RULE.replace('N', str(bits))}")
            if self._above_bit_depth:
                k = len(self._above_bit_depth)
                verb = "has" if k == 1 else "have"
                note += f"; {k} {self._unit(k)} {verb} values above {2**bits - 1}, clipped to 255"
            out["pixel_scaling"] = note
        return out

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

    def iter_chunks(self, split: str, n: int, chunk_size: int | None = None, start: int = 0,
                    input_bit_depth: int = 8) -> Iterator[Chunk]:
        """Samples ``start .. start+n-1`` of ``split`` (n capped at the split's size), in chunks.

        ``input_bit_depth=16``: the images are uint16 and unscaled (:meth:`pixels`), for a
        detector whose ``input_bit_depth`` is 16; the default gives 8-bit images.
        """
        self.check_split(split)
        if isinstance(input_bit_depth, bool) or input_bit_depth not in INPUT_BIT_DEPTHS:
            raise UsageError(f"dataset {self.name}: input_bit_depth must be one of {list(INPUT_BIT_DEPTHS)}, "
                             f"got {input_bit_depth!r}")
        for label, value, low in (("n", n, 0), ("start", start, 0),
                                  ("chunk_size", DEFAULT_CHUNK if chunk_size is None else chunk_size, 1)):
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < low:
                raise UsageError(f"dataset {self.name}: {label} must be an integer >= {low}, got {value!r}")
        size = DEFAULT_CHUNK if chunk_size is None else int(chunk_size)
        members = self._splits[split]
        first, last = min(int(start), len(members)), min(int(start) + int(n), len(members))
        return self._stream(members, first, last, size, int(input_bit_depth))

    def _stream(self, members: list[int], first: int, last: int, size: int,
                input_bit_depth: int = 8) -> Iterator[Chunk]:
        pixel_bytes = max(1, self._pixels_per_sample()) * (input_bit_depth // 8)
        size = max(1, min(size, MAX_CHUNK_BYTES // pixel_bytes))
        for lo in range(first, last, size):
            hi = min(lo + size, last)
            which = members[lo:hi]
            images = self._read(which, input_bit_depth)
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
            **self._describe_pixels(),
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
