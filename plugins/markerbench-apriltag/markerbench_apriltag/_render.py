"""AprilTag images from the library's own code tables, rendered at exactly known sub-pixel poses.

The tag layouts come from libapriltag itself (``tagXXX_create`` + ``apriltag_to_image``,
its public C API, loaded from the shared library that the apriltag-python wheel ships),
so every family the detector accepts can be rendered, the ones OpenCV lacks included.

A tag image is scaled up to ``cell_px`` pixels per cell, warped through a known
homography into an image ``ss`` times finer than the output (``cv2.warpPerspective``,
bilinear) and box-filtered down (``cv2.resize(INTER_AREA)``): a camera integrating light
over each pixel. All coordinates are markerbench's (origin at the centre of the top-left
pixel); between the fine image and the output, pixel centres map as
``x = (x_ss + 0.5) / ss - 0.5``. In a source image of ``cell_px`` px per cell, the
border square of a tag whose ``width_at_border`` square starts ``o`` cells in has its
top-left corner on pixel edge ``o * cell_px``, i.e. at centre coordinate ``o * cell_px - 0.5``.
"""

from __future__ import annotations

import ctypes
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np


class _ImageU8(ctypes.Structure):
    """libapriltag's image_u8_t."""

    _fields_ = [("width", ctypes.c_int32), ("height", ctypes.c_int32), ("stride", ctypes.c_int32),
                ("buf", ctypes.POINTER(ctypes.c_uint8))]


class _Family(ctypes.Structure):
    """libapriltag's apriltag_family_t (apriltag.h, 3.x); checked against the family's name on use."""

    _fields_ = [("ncodes", ctypes.c_uint32), ("codes", ctypes.POINTER(ctypes.c_uint64)),
                ("width_at_border", ctypes.c_int), ("total_width", ctypes.c_int),
                ("reversed_border", ctypes.c_bool), ("nbits", ctypes.c_uint32),
                ("bit_x", ctypes.POINTER(ctypes.c_uint32)), ("bit_y", ctypes.POINTER(ctypes.c_uint32)),
                ("h", ctypes.c_uint32), ("name", ctypes.c_char_p), ("impl", ctypes.c_void_p)]


@dataclass(frozen=True)
class FamilyLayout:
    """What a family's tags look like: their cells and where the detected border square lies."""

    name: str
    ncodes: int
    nbits: int
    min_hamming: int
    width_at_border: int  # side of the square whose corners the detector returns, in cells
    total_width: int  # side of the whole tag image, in cells
    reversed_border: bool


@lru_cache(maxsize=1)
def _library() -> ctypes.CDLL:
    """The libapriltag that apriltag-python's extension module is linked against."""
    import apriltag

    here = Path(apriltag.__file__).parent
    for pattern in ("libapriltag.so.3", "libapriltag*.so*", "libapriltag*.dylib", "*apriltag*.dll"):
        hits = sorted(here.glob(pattern))
        if hits:
            lib = ctypes.CDLL(str(hits[0]))
            lib.apriltag_to_image.restype = ctypes.POINTER(_ImageU8)
            lib.apriltag_to_image.argtypes = [ctypes.POINTER(_Family), ctypes.c_uint32]
            lib.image_u8_destroy.restype = None
            lib.image_u8_destroy.argtypes = [ctypes.POINTER(_ImageU8)]
            return lib
    raise RuntimeError(f"markerbench-apriltag: no libapriltag shared library beside {apriltag.__file__}")


@contextmanager
def _open_family(family: str) -> Iterator[ctypes._Pointer]:
    """libapriltag's ``{family}_create()``, destroyed on exit; its name is checked against ``family``."""
    lib = _library()
    create, destroy = getattr(lib, f"{family}_create"), getattr(lib, f"{family}_destroy")
    create.restype, create.argtypes = ctypes.POINTER(_Family), []
    destroy.restype, destroy.argtypes = None, [ctypes.POINTER(_Family)]
    fam = create()
    try:
        name = fam.contents.name or b""
        if name.decode(errors="replace") != family:  # the struct no longer reads as apriltag.h 3.x lays it out
            raise RuntimeError(f"markerbench-apriltag: libapriltag's {family} family struct does not read back "
                               f"(name {name!r}): the library's layout changed")
        yield fam
    finally:
        destroy(fam)


@lru_cache(maxsize=16)
def family_layout(family: str) -> FamilyLayout:
    """The cell layout of an AprilTag family as libapriltag defines it."""
    with _open_family(family) as fam:
        f = fam.contents
        return FamilyLayout(family, int(f.ncodes), int(f.nbits), int(f.h), int(f.width_at_border),
                            int(f.total_width), bool(f.reversed_border))


@lru_cache(maxsize=256)
def _tag_image(family: str, idx: int) -> np.ndarray:
    lib = _library()
    with _open_family(family) as fam:
        ptr = lib.apriltag_to_image(fam, idx)
    try:
        im = ptr.contents
        rows = np.ctypeslib.as_array(im.buf, shape=(im.height, im.stride))
        out = rows[:, : im.width].copy()
    finally:
        lib.image_u8_destroy(ptr)
    out.setflags(write=False)
    return out


def tag_image(family: str, idx: int) -> np.ndarray:
    """Tag ``idx`` of ``family``: a (total_width, total_width) uint8 image, one pixel per cell (0 / 255),
    in OpenCV's orientation, whose top-left, top-right, bottom-right, bottom-left border corners are
    the plugin's corners k = 0..3.

    libapriltag's ``apriltag_to_image`` draws the tag turned by 180 degrees from the way
    ``cv2.aruco.generateImageMarker`` draws the same DICT_APRILTAG_* marker (checked cell for
    cell on the four families both have); it is turned back here, for every family.
    """
    n = family_layout(family).ncodes
    if not 0 <= idx < n:
        raise ValueError(f"{family} has ids 0..{n - 1}, got {idx}")
    return np.rot90(_tag_image(family, int(idx)), 2).copy()


def render_warped(src: np.ndarray, h_src_to_out: np.ndarray, shape: tuple[int, int], ss: int = 8,
                  fill: float = 255.0) -> np.ndarray:
    """``src`` (2-D) warped by the 3x3 ``h_src_to_out`` (pixel-centre coordinates) into ``shape``, ss x supersampled.

    Returns a float64 (H, W) image (not rounded, so that several layers can be summed).
    """
    h, w = shape
    up = np.array([[ss, 0.0, (ss - 1) / 2.0], [0.0, ss, (ss - 1) / 2.0], [0.0, 0.0, 1.0]])
    fine = cv2.warpPerspective(np.asarray(src, np.float32), up @ h_src_to_out, (w * ss, h * ss),
                               flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=fill)
    return cv2.resize(fine, (w, h), interpolation=cv2.INTER_AREA).astype(np.float64)


def border_square(n_cells: int, inset_cells: float, cell_px: int) -> np.ndarray:
    """(4, 2) TL, TR, BR, BL corners, in source pixel-centre coordinates, of the square of
    ``n_cells`` cells that starts ``inset_cells`` cells into an image of ``cell_px`` px per cell."""
    a = inset_cells * cell_px - 0.5
    b = (inset_cells + n_cells) * cell_px - 0.5
    return np.array([[a, a], [b, a], [b, b], [a, b]], np.float64)


def render_tags(tags: list[np.ndarray], width_at_border: int, quads: np.ndarray, shape: tuple[int, int],
                cell_px: int = 16, ss: int = 8, dark: float = 0.0, bright: float = 255.0,
                background: float = 255.0) -> np.ndarray:
    """Tag images (one pixel per cell, e.g. from :func:`tag_image` or OpenCV) drawn so that the corners
    of each tag's ``width_at_border`` square land on ``quads`` (N, 4, 2: TL, TR, BR, BL).

    The tags must not overlap. Returns the (H, W) uint8 image.
    """
    acc = np.zeros(shape, np.float64)
    for tag, quad in zip(tags, np.asarray(quads, np.float64)):
        n = tag.shape[0]
        src = np.kron(dark + (bright - dark) * (np.asarray(tag, np.float64) / 255.0), np.ones((cell_px, cell_px)))
        corners = border_square(width_at_border, (n - width_at_border) / 2.0, cell_px)
        h = cv2.getPerspectiveTransform(corners.astype(np.float32), quad.astype(np.float32)).astype(np.float64)
        acc += render_warped(src, h, shape, ss, background) - background  # each layer: 0 outside its tag
    return np.clip(np.rint(background + acc), 0, 255).astype(np.uint8)


def square_quads(centres: np.ndarray, side: float, angles_deg: np.ndarray, jitter: float = 0.0,
                 seed: int = 0) -> np.ndarray:
    """(N, 4, 2) quads: squares of ``side`` px about ``centres`` (N, 2), turned clockwise on screen by
    ``angles_deg`` (N,), each corner moved by up to ``jitter`` px (a mild perspective)."""
    rng = np.random.default_rng(seed)
    base = 0.5 * side * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], np.float64)
    out = []
    for c, a in zip(np.asarray(centres, np.float64), np.deg2rad(angles_deg)):
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])  # y down: positive a turns clockwise
        out.append(c + base @ rot.T + rng.uniform(-jitter, jitter, (4, 2)))
    return np.array(out)
