"""Hostile annotation files: wrong id types, numbers out of range, deep JSON, symbolic links
out of the folder, duplicate rows and one file under two names. Each is a one-line
problem naming the file and the row or entry: strict stops, otherwise the sample is skipped."""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from markerbench.datasets.folder import FolderDataset
from markerbench.datasets.user import (
    MAX_JSON_DEPTH,
    parse_integer,
    parse_number,
    read_json,
)
from markerbench.datasets.video import VideoDataset
from markerbench.errors import DatasetError

H, W = 30, 40
POINTS = {f"img{i}.png": (10.0 + i, 12.0) for i in range(4)}
HUGE_INT = "9" * 10_000


def image(x: float, y: float) -> np.ndarray:
    im = np.full((H, W), 20, np.uint8)
    im[int(y) - 1 : int(y) + 2, int(x) - 1 : int(x) + 2] = 220
    return im


def folder(root: Path, rows: list[str] | None = None, coco: dict | None = None) -> Path:
    """Four one-dot images plus annotations.csv (``rows`` after the header) or annotations.json."""
    root.mkdir(parents=True, exist_ok=True)
    for name, (x, y) in POINTS.items():
        cv2.imwrite(str(root / name), image(x, y))
    if coco is not None:
        (root / "annotations.json").write_text(json.dumps(coco))
    else:
        if rows is None:
            rows = [f"{n},{x:g},{y:g}" for n, (x, y) in POINTS.items()]
        (root / "annotations.csv").write_text("\n".join(["file,x,y", *rows]) + "\n")
    return root


def coco_doc() -> dict:
    names = list(POINTS)
    return {"images": [{"id": i, "file_name": n, "width": W, "height": H} for i, n in enumerate(names)],
            "annotations": [{"image_id": i, "keypoints": [*POINTS[n], 2]} for i, n in enumerate(names)]}


def strict_and_lenient(root: Path, message: str, skipped: int = 1, listed: int = len(POINTS)) -> FolderDataset:
    """Strict raises a DatasetError carrying ``message``; lenient skips ``skipped`` of the ``listed``
    samples, saying so."""
    with pytest.raises(DatasetError, match="strict") as exc:
        FolderDataset(path=str(root), strict=True)
    assert message in str(exc.value) and "\n" not in str(exc.value)
    ds = FolderDataset(path=str(root), tune_on_test=True)
    assert any(message in p for p in ds.problems), ds.problems
    assert ds.skipped_samples == skipped and ds.describe()["samples"] == listed - skipped
    assert all("\n" not in p and len(p) < 600 for p in ds.problems)  # one readable line each
    return ds


# -- COCO ids ----------------------------------------------------------------------------------

@pytest.mark.parametrize("iid", [[], {}, True, None, 1.5])
def test_coco_image_id_of_the_wrong_type_names_the_annotation(tmp_path, iid):
    doc = coco_doc()
    doc["annotations"][2]["image_id"] = iid
    root = folder(tmp_path / "d", coco=doc)
    with pytest.raises(DatasetError, match="strict") as exc:
        FolderDataset(path=str(root), strict=True)
    assert "annotations.json: annotations[2]: image_id" in str(exc.value)
    assert "must be an integer or string" in str(exc.value)
    ds = FolderDataset(path=str(root), tune_on_test=True)
    assert any("annotations[2]: image_id" in p for p in ds.problems)
    # the annotation is left out; its image stays, as a negative, like an unmatched image_id
    assert ds.describe()["points"] == len(POINTS) - 1


def test_coco_image_entry_id_of_the_wrong_type(tmp_path):
    doc = coco_doc()
    doc["images"][1]["id"] = [1]
    root = folder(tmp_path / "d", coco=doc)
    ds = FolderDataset(path=str(root), tune_on_test=True)
    assert any("images[1] (img1.png): needs an 'id' (integer or string), got [1]" in p for p in ds.problems)


# -- numbers out of range --------------------------------------------------------------------

def _raw_coco(root: Path, replace: str, by: str) -> None:
    text = json.dumps(coco_doc())
    assert replace in text
    (root / "annotations.json").write_text(text.replace(replace, by, 1))


@pytest.mark.parametrize("replace, by, message", [
    ('"keypoints": [11.0, 12.0, 2]', '"keypoints": [11.0, 1e400, 2]',
     ("annotations.json: annotations[1] (image img1.png): 'keypoints' must hold finite numbers, "
      "got <out-of-range number 1e400> at keypoints[1]")),
    ('"keypoints": [11.0, 12.0, 2]', f'"keypoints": [{HUGE_INT}, 12.0, 2]',
     ("annotations[1] (image img1.png): 'keypoints' must hold finite numbers, got <out-of-range number "
      "999999999999... (10000 characters)>")),
    ('"keypoints": [11.0, 12.0, 2]', '"keypoints": [NaN, 12.0, 2]', "annotations[1] (image img1.png)"),
    ('"width": 40', f'"width": {HUGE_INT}', "images[0] (img0.png): width and height must be positive integers"),
])
def test_coco_numbers_out_of_range_name_the_entry(tmp_path, replace, by, message):
    root = folder(tmp_path / "d", coco=coco_doc())
    _raw_coco(root, replace, by)
    strict_and_lenient(root, message)


def test_coco_huge_image_id_is_refused_not_crashed(tmp_path):
    root = folder(tmp_path / "d", coco=coco_doc())
    _raw_coco(root, '"id": 3,', f'"id": {HUGE_INT},')
    ds = FolderDataset(path=str(root), tune_on_test=True)
    assert any("images[3] (img3.png): needs an 'id' (integer or string), got <out-of-range number" in p
               for p in ds.problems)


@pytest.mark.parametrize("cell, message", [
    ("1e400", "x='1e400' is not a finite number (too large)"),
    (HUGE_INT, "is not a finite number (too large)"),
    ("1_0", "x='1_0' is not a number"),
    ("inf", "x='inf' is not a finite number"),
])
def test_csv_numbers_out_of_range_name_the_line(tmp_path, cell, message):
    rows = [f"{n},{x:g},{y:g}" for n, (x, y) in POINTS.items()]
    rows[1] = f"img1.png,{cell},12"
    root = folder(tmp_path / "d", rows)
    ds = strict_and_lenient(root, message)
    assert any(p.startswith(f"{root / 'annotations.csv'} line 3: ") for p in ds.problems)


def test_csv_ids_must_fit_in_64_bits(tmp_path):
    root = tmp_path / "d"
    folder(root)
    rows = ["file,x,y,id"] + [f"{n},{x:g},{y:g},{k}" for k, (n, (x, y)) in enumerate(POINTS.items())]
    rows[2] = f"img1.png,11,12,{10**30}"
    (root / "annotations.csv").write_text("\n".join(rows) + "\n")
    strict_and_lenient(root, "annotations.csv line 3: id='1000000000000000000000000000000' is out of range "
                             "(64-bit integers)")


def test_cell_parsers():
    assert parse_number("x", "-1.5e2") == -150.0 and parse_number("x", ".5") == 0.5
    assert parse_integer("id", "+7") == 7 and parse_integer("id", str(2**63 - 1)) == 2**63 - 1
    assert parse_integer("id", str(2**63)) == "id='9223372036854775808' is out of range (64-bit integers)"
    assert parse_integer("id", "1.0") == "id='1.0' is not an integer"
    long = parse_integer("id", HUGE_INT)
    assert "(10000 characters)" in long and len(long) < 120  # the cell is cut short in the message


# -- deep JSON ---------------------------------------------------------------------------------

@pytest.mark.parametrize("depth", [MAX_JSON_DEPTH + 5, 100_000])  # parsed then refused; beyond the parser
def test_deeply_nested_json_is_refused_with_its_position(tmp_path, depth):
    root = folder(tmp_path / "d", coco=coco_doc())
    (root / "annotations.json").write_text('{"images": [],\n "x": ' + "[" * depth + "]" * depth + "}")
    with pytest.raises(DatasetError) as exc:
        FolderDataset(path=str(root))  # not strict: a file that cannot be read is always fatal
    text = str(exc.value)
    assert f"annotations.json: line 2 column {6 + MAX_JSON_DEPTH}: JSON nested deeper than {MAX_JSON_DEPTH}" in text


def test_deep_dataset_json_and_brackets_inside_strings(tmp_path):
    root = folder(tmp_path / "d")
    (root / "dataset.json").write_text('{"reference": ' + "[" * 5000 + "]" * 5000 + "}")
    with pytest.raises(DatasetError, match=r"dataset.json: line 1 column \d+: JSON nested deeper"):
        FolderDataset(path=str(root))
    # brackets in strings do not nest
    (root / "dataset.json").write_text(json.dumps({"description": "[" * 500 + "{" * 500}))
    assert read_json(root / "dataset.json")["description"].startswith("[[[")
    assert FolderDataset(path=str(root), tune_on_test=True).describe()["description"].startswith("[[[")


# -- symbolic links ------------------------------------------------------------------------------

def _symlink(link: Path, target: Path) -> None:
    try:
        os.symlink(target, link)
    except (OSError, NotImplementedError):
        pytest.skip("no symbolic links here")


def test_symlink_out_of_the_folder_is_refused(tmp_path):
    root = folder(tmp_path / "d")
    outside = tmp_path / "secret.png"
    cv2.imwrite(str(outside), image(*POINTS["img2.png"]))
    (root / "img2.png").unlink()
    _symlink(root / "img2.png", outside)
    strict_and_lenient(root, f"annotations.csv line 4: image file img2.png resolves to {outside.resolve()}, "
                             f"outside the dataset folder {root.resolve()}")


def test_symlinked_directory_out_of_the_folder_is_refused(tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    cv2.imwrite(str(elsewhere / "a.png"), image(5, 5))
    root = folder(tmp_path / "d", [f"{n},{x:g},{y:g}" for n, (x, y) in POINTS.items()] + ["sub/a.png,5,5"])
    _symlink(root / "sub", elsewhere)
    with pytest.raises(DatasetError, match="sub/a.png resolves to .*outside the dataset folder"):
        FolderDataset(path=str(root), strict=True)
    ds = FolderDataset(path=str(root), tune_on_test=True)
    assert ds.skipped_samples == 1 and ds.describe()["samples"] == len(POINTS)


def test_a_link_to_another_listed_image_is_one_image_listed_twice(tmp_path):
    root = folder(tmp_path / "d", [f"{n},{x:g},{y:g}" for n, (x, y) in POINTS.items()] + ["alias.png,10,12"])
    _symlink(root / "alias.png", root / "img0.png")
    strict_and_lenient(root, "image file img0.png is the same file as alias.png (img0.png)", skipped=2, listed=5)


def test_a_link_that_stays_inside_the_folder_is_fine(tmp_path):
    root = folder(tmp_path / "d", [f"{n},{x:g},{y:g}" for n, (x, y) in POINTS.items()] + ["link.png,5,5"])
    (root / "raw").mkdir()
    cv2.imwrite(str(root / "raw" / "b.png"), image(5, 5))  # not listed itself
    _symlink(root / "link.png", root / "raw" / "b.png")
    ds = FolderDataset(path=str(root), strict=True, tune_on_test=True)
    assert ds.describe()["samples"] == len(POINTS) + 1 and ds.problems == []


# -- duplicates ----------------------------------------------------------------------------------

def test_duplicate_csv_row(tmp_path):
    rows = [f"{n},{x:g},{y:g}" for n, (x, y) in POINTS.items()] + ["img1.png,11.0,12"]
    root = folder(tmp_path / "d", rows)
    strict_and_lenient(root, "annotations.csv line 6: repeats the marker at (11, 12) of "
                             f"{root.resolve() / 'annotations.csv'} line 3 (duplicate row); image skipped")


def test_duplicate_negative_row(tmp_path):
    rows = [f"{n},{x:g},{y:g}" for n, (x, y) in POINTS.items()] + ["neg.png,,", "neg.png,,"]
    root = folder(tmp_path / "d", rows)
    cv2.imwrite(str(root / "neg.png"), image(1, 1))
    with pytest.raises(DatasetError, match="line 7: repeats the row listing the image without markers"):
        FolderDataset(path=str(root), strict=True)


def test_duplicate_coco_keypoint(tmp_path):
    doc = coco_doc()
    doc["annotations"].append({"image_id": 2, "keypoints": [12.0, 12.0, 2]})
    root = folder(tmp_path / "d", coco=doc)
    strict_and_lenient(root, "annotations[4] (image img2.png) keypoint 0: repeats the marker at (12, 12) of "
                             f"{root.resolve() / 'annotations.json'}: annotations[2] (image img2.png) keypoint 0")


@pytest.mark.parametrize("spelling", ["./img1.png", "img1.png/", ".//img1.png"])
def test_one_file_under_two_names_in_csv(tmp_path, spelling):
    rows = [f"{n},{x:g},{y:g}" for n, (x, y) in POINTS.items()] + [f"{spelling},20,20"]
    root = folder(tmp_path / "d", rows)
    strict_and_lenient(root, f"line 6: {spelling!r} names the same file as 'img1.png'")


def test_one_file_under_two_names_in_coco(tmp_path):
    doc = coco_doc()
    doc["images"].append({"id": 9, "file_name": "./img3.png"})
    root = folder(tmp_path / "d", coco=doc)
    strict_and_lenient(root, "images[4]: file_name './img3.png' is also images[3] ('img3.png'); both skipped")


# -- video rows --------------------------------------------------------------------------------

def make_video(root: Path, extra_rows: list[str]) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    path = root / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (W, H), True)
    if not writer.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG .avi")
    for f in range(8):
        writer.write(cv2.cvtColor(image(10 + f, 12), cv2.COLOR_GRAY2BGR))
    writer.release()
    rows = ["frame,x,y"] + [f"{f},{10 + f},12" for f in range(8)] + extra_rows
    (root / "clip.csv").write_text("\n".join(rows) + "\n")
    return path


@pytest.mark.parametrize("row, message", [
    ("3,13,12.0", "clip.csv line 10: repeats the marker at (13, 12) of "),
    (f"{HUGE_INT},1,1", "(10000 characters) is out of range (64-bit integers)"),
    ("2,1e400,1", "clip.csv line 10: x='1e400' is not a finite number (too large); frame skipped"),
])
def test_video_rows(tmp_path, row, message):
    path = make_video(tmp_path / "v", [row])
    with pytest.raises(DatasetError, match="strict") as exc:
        VideoDataset(path=str(path), strict=True)
    assert message in str(exc.value)
    ds = VideoDataset(path=str(path))
    assert any(message in p for p in ds.problems) and ds.skipped_samples == 1


def test_absurdly_long_file_names_are_cut_short(tmp_path):
    long_name = "a" * 50_000 + ".png"
    root = folder(tmp_path / "d", [f"{n},{x:g},{y:g}" for n, (x, y) in POINTS.items()] + [f"{long_name},1,1"])
    ds = FolderDataset(path=str(root), tune_on_test=True)
    assert ds.skipped_samples == 1 and len(ds.problems) == 1
    assert "line 6: file name 'aaaa" in ds.problems[0] and "(50004 characters) is longer than any path" in \
        ds.problems[0] and len(ds.problems[0]) < 300
