"""The chess-corners book's clean refiner fixture, run through this plugin's detectors.

The book (benchmark chapter) renders a 45x45 checkerboard with 8 px cells, 8x8
supersampled, no blur, no noise, the true corner on a 6x6 grid of sub-pixel offsets
inside one cell (36 images), seeds each refiner at the rounded true corner and reports
the mean Euclidean error. Here the detector finds its own peak (no seed); the error of
the candidate nearest the true corner is reported. With 8x8 samples a rendered edge
moves to the nearest 1/8 px sample boundary, so the fixture's own truth is off by up to
1/16 px per axis (0.042 px at the offsets 1/3 and 2/3 px); the 32x32 rows remove that.

    python scripts/library_fixture.py
"""

from __future__ import annotations

import numpy as np

import markerbench
from markerbench_chess_corners import register_detectors
from markerbench_chess_corners._scene import render_chessboard

CELL, SIZE, GRID = 8.0, 45, 6


def fixture(ss: int = 8) -> list[tuple[np.ndarray, np.ndarray]]:
    """36 (45x45 uint8 image, (2,) true corner) pairs: the corner near the centre, 6x6 offsets in a cell."""
    out = []
    for fy in range(GRID):
        for fx in range(GRID):
            corner = np.array([22.0 + CELL * fx / GRID, 22.0 + CELL * fy / GRID])
            # board square (0, 0) at corner - 4 cells: the board (8x8 cells) covers the image
            h = np.array([[CELL, 0.0, corner[0] - 4 * CELL], [0.0, CELL, corner[1] - 4 * CELL], [0.0, 0.0, 1.0]])
            out.append((render_chessboard((8, 8), h, (SIZE, SIZE), ss=ss), corner))
    return out


def main() -> None:
    for ss in (8, 32):
        cases = fixture(ss)
        for cls in register_detectors():
            det = markerbench.get_detector(cls.name)
            err = []
            for image, corner in cases:
                got = det.detect(image)
                err.append(np.min(np.hypot(*(got.xy - corner).T)) if len(got) else np.nan)
            e = np.array(err)
            print(f"{ss}x{ss} samples  {cls.name:28s} mean {np.nanmean(e):.3f} px  p95 {np.nanpercentile(e, 95):.3f} px"
                  f"  max {np.nanmax(e):.3f} px  found {np.isfinite(e).sum()}/{len(e)}")


if __name__ == "__main__":
    main()
