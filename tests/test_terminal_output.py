"""What the terminal and the report heading say: the results table's frame columns, a folder dataset's title."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from markerbench.commands.cli import main
from markerbench.commands.table import print_results_table, print_tracking_table
from markerbench.detector import Detections, Detector
from markerbench.hookspecs import hookimpl
from markerbench.plugins import build_registry, set_registry
from markerbench.reporting.summary import title

PATCH_ROW = {"detector": "corner-subpix", "mode": "patch", "rmse_axis_px": 0.07, "rmse_px": 0.099, "f1": 0.982,
             "accuracy": 0.98, "fps_single": 5000.0, "fps_batch": 9000.0, "status": "ok", "error": None}
FRAME_ROW = {"detector": "shi-tomasi-subpix", "mode": "frame", "rmse_axis_px": 0.1012, "rmse_px": 0.143,
             "precision": 0.525, "recall": 0.936, "f1": 0.673, "ap": 0.835, "accuracy": None, "fps_single": 41.5,
             "fps_batch": 44.0, "status": "ok", "error": None}


def _table(capsys, rows: list[dict]) -> list[list[str]]:
    print_results_table(rows)
    return [line.split() for line in capsys.readouterr().out.splitlines()]


def test_frame_rows_show_precision_recall_and_ap(capsys) -> None:
    head, row, legend = _table(capsys, [FRAME_ROW])
    assert head == ["detector", "rmse_axis", "rmse", "P", "R", "F1", "AP", "fps_single", "fps_batch", "status"]
    assert row == ["shi-tomasi-subpix", "0.1012", "0.143", "0.525", "0.936", "0.673", "0.835", "42", "44", "ok"]
    assert "AP over all thresholds" in " ".join(legend) and "frames/s" in " ".join(legend)


def test_patch_tables_are_unchanged_and_mixed_tables_show_every_column(capsys) -> None:
    head, row = _table(capsys, [PATCH_ROW])
    assert head == ["detector", "rmse_axis", "rmse", "F1", "acc", "fps_single", "fps_batch", "status"]
    assert row == ["corner-subpix", "0.0700", "0.099", "0.982", "0.980", "5,000", "9,000", "ok"]
    head, patch, frame, _ = _table(capsys, [PATCH_ROW, FRAME_ROW])
    assert head[3:8] == ["P", "R", "F1", "AP", "acc"]
    assert patch[3:8] == ["-", "-", "0.982", "-", "0.980"] and frame[3:8] == ["0.525", "0.936", "0.673", "0.835", "-"]


def test_tracking_table_marks_what_needs_true_ids(capsys) -> None:
    print_tracking_table([{"detector": "shi-tomasi-subpix", "frames": 240, "recall": 0.9, "precision": 0.95,
                           "rmse_px": 0.2, "mota": None, "idf1": None, "motp_px": 0.15, "fps_tracking": 812.3,
                           "true_ids": False}])
    head, row, note = capsys.readouterr().out.splitlines()
    assert head.split() == ["detector", "frames", "recall", "precision", "rmse", "px", "MOTA", "IDF1", "MOTP", "px",
                            "frames/s"]
    assert row.split() == ["shi-tomasi-subpix", "240", "0.900", "0.950", "0.200", "-", "-", "0.150", "812.3"]
    assert "true marker ids" in note


class BrightSpots(Detector):
    """Centres of bright 3x3 spots (test detector for frame datasets)."""

    name = "bright-spots"
    description = "test: bright spots"
    modes = frozenset({"frame"})

    def detect(self, image: np.ndarray) -> Detections:
        _, _, stats, centroids = cv2.connectedComponentsWithStats((image > 128).astype(np.uint8))
        return Detections(np.asarray(centroids[1:], np.float64).reshape(-1, 2), stats[1:, cv2.CC_STAT_AREA] / 9.0)


class _Plugin:
    @hookimpl
    def register_detectors(self) -> list[type]:
        return [BrightSpots]


def test_a_folder_dataset_report_is_titled_with_its_dataset_json_name(tmp_path: Path, capsys) -> None:
    folder = tmp_path / "photos"
    folder.mkdir()
    rows = ["file,x,y"]
    for i in range(3):
        im = np.full((30, 40), 20, np.uint8)
        im[9:12, 10 + i:13 + i] = 230
        cv2.imwrite(str(folder / f"img{i}.png"), im)
        rows.append(f"img{i}.png,{11 + i},10")
    (folder / "annotations.csv").write_text("\n".join(rows) + "\n")
    (folder / "dataset.json").write_text(json.dumps({"name": "hangar-photos", "version": "2"}))
    set_registry(build_registry(extra_plugins=[_Plugin()], load_entrypoints=False))
    try:
        code = main(["run", "--dataset", f"folder:{folder}", "-D", "tune_on_test=true", "--detectors", "bright-spots",
                     "--no-fps", "--bootstrap", "0", "--quiet", "--out", str(tmp_path / "out")])
    finally:
        set_registry(None)
    assert code == 0, capsys.readouterr().err
    doc = json.loads((tmp_path / "out" / "results.json").read_text())
    assert title(doc) == "markerbench report — hangar-photos"
    assert (tmp_path / "out" / "report.md").read_text().splitlines()[0] == "# markerbench report — hangar-photos"
    assert title({"datasets": [{"name": "synthetic-easy"}]}) == "markerbench report — synthetic-easy"  # by name
