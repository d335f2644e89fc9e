"""Table I of the reference paper, as data, and which markerbench detector maps to which row.

Source: "High Speed Marker Tracking for Flight Tests" (Melo, Máximo, Castro, IEEE Latin
America Transactions 20(10), 2022), Table I, as transcribed in shared/paper-notes.md.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PaperRow:
    """One row of the paper's Table I.

    Attributes:
        model: the model's name as printed in the paper.
        rmse_axis_px: RMSE per coordinate over true positives, px (markerbench's ``rmse_axis_px``).
        f1: F1 score.
        accuracy: marker / no-marker accuracy.
        fps: throughput, patches per second, as printed.
        cnn: True for the paper's CNNs, whose FPS were measured on an integrated GPU in fp16.
    """

    model: str
    rmse_axis_px: float
    f1: float
    accuracy: float
    fps: float
    cnn: bool = False


TABLE_I: tuple[PaperRow, ...] = (
    PaperRow("Shi-Tomasi", 0.75, 0.87, 0.88, 39525),
    PaperRow("Harris", 1.06, 0.79, 0.82, 38022),
    PaperRow("SIFT", 2.72, 0.78, 0.81, 1167),
    PaperRow("cornerSubPix", 0.37, 0.86, 0.84, 24630),
    PaperRow("HSMT4FT", 0.086, 0.99, 0.99, 47944, cnn=True),
    PaperRow("Mixed Centroid", 0.11, 0.99, 0.99, 19679, cnn=True),
    PaperRow("HSMT4FT Wider", 0.067, 0.99, 0.99, 5252, cnn=True),
)

CITATION = (
    "Melo, Máximo, Castro, \"High Speed Marker Tracking for Flight Tests\", "
    "IEEE Latin America Transactions 20(10), 2022, Table I"
)

#: What a reader must know before comparing with the paper's columns.
NOTES: tuple[str, ...] = (
    f"Paper columns: {CITATION}; Intel i7-5500U, OpenVINO 2021.3, 24x24 patches of the paper's "
    "first (easy) data set, 16,000 positives and as many negatives. They are shown for every "
    "dataset but compare only with a run on the easy generator.",
    "The paper's RMSE is per coordinate (sqrt of the mean of dx² and dy² pooled), "
    "i.e. markerbench's rmse_axis_px = rmse_px/√2.",
    "The paper timed the classical detectors by single calls from Python; its CNN FPS "
    "(HSMT4FT, Mixed Centroid, HSMT4FT Wider) were measured on the laptop's integrated GPU "
    "after fp16 conversion, batch 32, not on a CPU in fp32. FPS from different machines are "
    "not comparable; compare FPS within one run.",
    "The paper seeded cornerSubPix with the rounded true position; only corner-subpix-oracle "
    "is mapped to that row.",
)

_BY_MODEL = {row.model: row for row in TABLE_I}


def paper_row(model: str | None) -> PaperRow | None:
    """The paper's Table I row of ``model`` (a detector's declared ``paper_row``), or None."""
    return None if model is None else _BY_MODEL.get(model)
