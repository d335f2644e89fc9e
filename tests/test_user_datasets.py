"""The user's own data: folder:DIR and video:FILE datasets, datasets/real/, validation, CLI."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

import markerbench
from markerbench.detector import Detections, Detector
from markerbench.errors import DatasetError, UsageError
from markerbench.datasets.folder import FolderDataset
from markerbench.hookspecs import hookimpl
from markerbench.options import Option
from markerbench.plugins import build_registry
from markerbench.reporting.dataset_notes import dataset_notes
from markerbench.datasets.real import real_dataset_classes
from markerbench.datasets.video import VideoDataset

H, W = 40, 60
# Image i has dots at these integer centres (origin at the centre of the top-left pixel).
DOTS = {i: [(10.0 + 3 * i, 12.0), (40.0, 25.0 + i)] for i in range(8)}
NEGATIVE = "neg.png"


def dot_image(points, shape=(H, W)) -> np.ndarray:
    im = np.full(shape, 20, np.uint8)
    for x, y in points:
        im[int(y) - 1 : int(y) + 2, int(x) - 1 : int(x) + 2] = 220
    return im


def make_folder(root: Path, csv: bool = True, coco: bool = False, meta: dict | None = None) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    for i, pts in DOTS.items():
        cv2.imwrite(str(root / f"img{i}.png"), cv2.cvtColor(dot_image(pts), cv2.COLOR_GRAY2BGR))
    cv2.imwrite(str(root / NEGATIVE), dot_image([]))
    if csv:
        rows = ["file,x,y,id"] + [f"img{i}.png,{x:g},{y:g},{10 * i + k}" for i, pts in DOTS.items()
                                  for k, (x, y) in enumerate(pts)] + [f"{NEGATIVE},,,"]
        (root / "annotations.csv").write_text("\n".join(rows) + "\n")
    if coco:
        names = [f"img{i}.png" for i in DOTS] + [NEGATIVE]
        doc = {"images": [{"id": 100 + j, "file_name": n, "width": W, "height": H} for j, n in enumerate(names)],
               "annotations": []}
        for i, pts in DOTS.items():
            kps = []
            for x, y in pts:
                kps += [x + 0.5, y + 0.5, 2]  # COCO-style pixel-corner coordinates
            kps += [0, 0, 0]  # an unlabelled keypoint: ignored
            doc["annotations"].append({"image_id": 100 + i, "keypoints": kps, "keypoint_ids": [1, 2, 3]})
        (root / "annotations.json").write_text(json.dumps(doc))
    if meta is not None:
        (root / "dataset.json").write_text(json.dumps(meta))
    return root


def all_samples(ds, split):
    return [s for c in ds.iter_chunks(split, 1000, chunk_size=3) for s in c.samples()]


# -- folder: loading -------------------------------------------------------------------------

def test_folder_csv_loads_with_points_ids_and_negatives(tmp_path):
    root = make_folder(tmp_path / "d")
    ds = markerbench.get_dataset(f"folder:{root}")
    assert isinstance(ds, FolderDataset) and ds.mode == "frame" and ds.name == "folder"
    assert ds.size("train") == 0 and ds.size("tune") + ds.size("test") == 9
    assert ds.image_shape == (H, W)
    seen = {}
    for split in ("tune", "test"):
        for s in all_samples(ds, split):
            assert s.image.dtype == np.uint8 and s.image.shape == (H, W)
            seen[s.meta["file"]] = s
    assert set(seen) == {f"img{i}.png" for i in DOTS} | {NEGATIVE}
    s3 = seen["img3.png"]
    assert s3.points.tolist() == [list(p) for p in DOTS[3]] and s3.ids.tolist() == [30, 31]
    assert s3.image[int(DOTS[3][0][1]), int(DOTS[3][0][0])] == 220  # the truth is on the dot
    assert seen[NEGATIVE].points.shape == (0, 2) and seen[NEGATIVE].ids.shape == (0,)
    d = ds.describe()
    assert d["skipped_samples"] == 0 and d["problems"] == [] and d["annotation_format"] == "csv"
    assert d["sizes"]["tune"] == ds.size("tune") and d["points"] == 16 and d["version"] == "unversioned"


def test_folder_coco_json_with_corner_origin(tmp_path):
    root = make_folder(tmp_path / "d", csv=False, coco=True)
    ds = markerbench.get_dataset(f"folder:{root}", origin="corner")
    pts = {s.meta["file"]: s for split in ("tune", "test") for s in all_samples(ds, split)}
    assert len(pts) == 9
    assert pts["img2.png"].points.tolist() == [list(p) for p in DOTS[2]]  # 0.5 subtracted
    assert pts["img2.png"].ids.tolist() == [1, 2]  # v=0 keypoint ignored
    assert pts[NEGATIVE].points.shape == (0, 2)
    # origin=center (the default) keeps the numbers as written
    centre = markerbench.get_dataset(f"folder:{root}")
    s = {x.meta["file"]: x for split in ("tune", "test") for x in all_samples(centre, split)}
    assert s["img2.png"].points.tolist() == [[x + 0.5, y + 0.5] for x, y in DOTS[2]]
    assert centre.describe()["annotation_format"] == "coco-keypoints"


def test_dataset_json_is_carried_into_describe_and_origin(tmp_path):
    meta = {"name": "my-board", "version": "3", "description": "d", "licence": "CC0", "source": "me",
            "origin": "corner", "reference": {"method": "saddle fit", "fit_residual_px": {"img0.png": 0.1},
                                              "seeded_by": "hand clicks"}}
    root = make_folder(tmp_path / "d", csv=False, coco=True, meta=meta)
    d = markerbench.get_dataset(f"folder:{root}").describe()
    assert d["version"] == "3" and d["title"] == "my-board" and d["licence"] == "CC0" and d["origin"] == "corner"
    assert d["reference"]["method"] == "saddle fit" and d["skipped_samples"] == 0
    notes = dataset_notes({"datasets": [d]})
    assert any("reference positions by saddle fit" in n and "fit residual median 0.1 px" in n
               and "hand clicks" in n for n in notes)


# -- folder: splits ---------------------------------------------------------------------------

def test_splits_are_deterministic_stable_and_configurable(tmp_path):
    root = make_folder(tmp_path / "d")
    a = markerbench.get_dataset(f"folder:{root}")
    b = markerbench.get_dataset(f"folder:{root}", seed=123)  # the seed does not move images
    files = lambda ds, split: [s.meta["file"] for s in all_samples(ds, split)]  # noqa: E731
    assert files(a, "test") == files(b, "test") and files(a, "tune") == files(b, "tune")
    assert a.fingerprint == b.fingerprint
    # Adding an image never moves an existing one to another split.
    cv2.imwrite(str(root / "extra.png"), dot_image([]))
    with (root / "annotations.csv").open("a") as f:
        f.write("extra.png,,,\n")
    c = markerbench.get_dataset(f"folder:{root}")
    assert set(files(a, "test")) <= set(files(c, "test")) and set(files(a, "tune")) <= set(files(c, "tune"))
    assert c.fingerprint != a.fingerprint
    third = markerbench.get_dataset(f"folder:{root}", split_fractions="1,1,1")
    assert third.size("train") > 0 and sum(third.size(s) for s in ("train", "tune", "test")) == 10
    # n is capped at the split, start pages on
    assert sum(len(ch) for ch in a.iter_chunks("test", 10_000)) == a.size("test")
    assert [s.meta["file"] for s in a.samples("test", 2)] == files(a, "test")[:2]
    tail = [s.meta["file"] for ch in a.iter_chunks("test", 100, start=1) for s in ch.samples()]
    assert tail == files(a, "test")[1:]


def test_too_few_images_suggest_tune_on_test(tmp_path):
    root = tmp_path / "one"
    root.mkdir()
    cv2.imwrite(str(root / "a.png"), dot_image([(10, 10)]))
    (root / "annotations.csv").write_text("file,x,y\na.png,10,10\n")
    with pytest.raises(UsageError, match=r"split is empty: 1 usable image .*tune_on_test=true"):
        markerbench.get_dataset(f"folder:{root}")
    ds = markerbench.get_dataset(f"folder:{root}", tune_on_test="true")
    assert ds.size("tune") == ds.size("test") == 1
    d = ds.describe()
    assert d["tune_on_test"] is True
    assert any("tuned on the test images" in n for n in dataset_notes({"datasets": [d]}))


# -- folder: validation -------------------------------------------------------------------------

def _edit_csv(root: Path, line: int, text: str) -> None:
    lines = (root / "annotations.csv").read_text().splitlines()
    lines[line - 1] = text
    (root / "annotations.csv").write_text("\n".join(lines) + "\n")


SAMPLE_PROBLEMS = {
    "non-numeric": (lambda r: _edit_csv(r, 3, "img0.png,abc,12,1"), "annotations.csv line 3: x='abc' is not a number"),
    "nan": (lambda r: _edit_csv(r, 3, "img0.png,nan,12,1"), "annotations.csv line 3: x='nan' is not a finite number"),
    "columns": (lambda r: _edit_csv(r, 4, "img1.png,13,12"), "annotations.csv line 4: expected 4 columns"),
    "half-empty": (lambda r: _edit_csv(r, 4, "img1.png,13,,11"), "annotations.csv line 4: y is empty"),
    "missing-image": (lambda r: _edit_csv(r, 2, "nope.png,10,12,0"),
                      "annotations.csv line 2: image file nope.png not found"),
    "not-an-image": (lambda r: (r / "img0.png").write_bytes(b"not a png"), "img0.png: cannot read the image"),
    "outside": (lambda r: _edit_csv(r, 2, "img0.png,60,12,0"), "annotations.csv line 2: point (60, 12) is outside "
                "img0.png (60x40"),
    "escape": (lambda r: _edit_csv(r, 2, "../img0.png,10,12,0"), "must be a path relative to"),
    "id-missing": (lambda r: _edit_csv(r, 2, "img0.png,10,12,"), "annotations.csv line 2: marker without an id"),
}


@pytest.mark.parametrize("case", sorted(SAMPLE_PROBLEMS))
def test_bad_samples_strict_raises_else_skipped_and_counted(tmp_path, case):
    edit, message = SAMPLE_PROBLEMS[case]
    root = make_folder(tmp_path / "d")
    edit(root)
    with pytest.raises(DatasetError, match="strict") as exc:
        markerbench.get_dataset(f"folder:{root}", strict=True)
    assert message in str(exc.value) and str(root) in str(exc.value)
    ds = markerbench.get_dataset(f"folder:{root}", tune_on_test=True)
    assert any(message in p for p in ds.problems), ds.problems
    d = ds.describe()
    renamed = case in ("missing-image", "escape")  # the row names another file; img0.png keeps its other row
    assert d["skipped_samples"] == 1 and d["samples"] == (9 if renamed else 8) and d["problems"] == ds.problems
    notes = dataset_notes({"datasets": [d]})
    assert any("1 sample skipped (see results.json `datasets[].problems`)" in n for n in notes)


COCO_PROBLEMS = {
    "size": (lambda doc: doc["images"][0].update(width=99), "annotations.json: images[0]: says img0.png is 99x40"),
    "duplicate": (lambda doc: doc["images"][1].update(file_name="img0.png"),
                  "annotations.json: images[1]: file_name 'img0.png' is also images[0]"),
    "keypoints": (lambda doc: doc["annotations"][0].update(keypoints=[1, 2]),
                  "annotations.json: annotations[0] (image img0.png): 'keypoints' must be a list"),
    "image-id": (lambda doc: doc["annotations"][0].update(image_id=999),
                 "annotations.json: annotations[0]: image_id 999 is not the id"),
}


@pytest.mark.parametrize("case", sorted(COCO_PROBLEMS))
def test_coco_problems_name_the_entry(tmp_path, case):
    edit, message = COCO_PROBLEMS[case]
    root = make_folder(tmp_path / "d", csv=False, coco=True)
    doc = json.loads((root / "annotations.json").read_text())
    edit(doc)
    (root / "annotations.json").write_text(json.dumps(doc))
    with pytest.raises(DatasetError, match="strict") as exc:
        FolderDataset(path=str(root), strict=True)
    assert message in str(exc.value)
    ds = FolderDataset(path=str(root), tune_on_test=True)
    assert any(message in p for p in ds.problems) and ds.describe()["problems_total"] >= 1


@pytest.mark.parametrize("setup, message", [
    (lambda r: _edit_csv(r, 1, "name,x,y"), "annotations.csv line 1: bad header: expected file,x,y or file,x,y,id"),
    (lambda r: (r / "annotations.csv").unlink(), "no annotations in"),
    (lambda r: (r / "annotations.json").write_text("{}"), "both annotations.csv and annotations.json"),
    (lambda r: (r / "dataset.json").write_text("{\n  'bad'"), "dataset.json: line 2 column 3: invalid JSON"),
])
def test_unusable_folders_always_raise(tmp_path, setup, message):
    root = make_folder(tmp_path / "d")
    setup(root)
    with pytest.raises(DatasetError) as exc:
        FolderDataset(path=str(root))  # not strict: still fatal
    assert message in str(exc.value)


def test_missing_directory_and_missing_path(tmp_path):
    with pytest.raises(DatasetError, match="does not exist"):
        markerbench.get_dataset(f"folder:{tmp_path / 'nope'}")
    with pytest.raises(UsageError, match="give a path after 'folder:'"):
        markerbench.get_dataset("folder:")
    with pytest.raises(UsageError, match="--dataset folder:PATH"):
        markerbench.get_dataset("folder")


# -- video ------------------------------------------------------------------------------------

N_FRAMES = 12
VIDEO_DOTS = {f: [(8.0 + 3 * f, 10.0), (50.0, 30.0)] for f in range(9)}  # frame 9 negative; 10, 11 unannotated


def make_video(root: Path) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    path = root / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (W, H), True)
    if not writer.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG .avi")
    for f in range(N_FRAMES):
        writer.write(cv2.cvtColor(dot_image(VIDEO_DOTS.get(f, [])), cv2.COLOR_GRAY2BGR))
    writer.release()
    rows = ["frame,x,y"] + [f"{f},{x:g},{y:g}" for f, pts in VIDEO_DOTS.items() for x, y in pts]
    rows.append("9,,")  # frame 9 listed with no markers (a negative)
    (root / "clip.csv").write_text("\n".join(rows) + "\n")
    return path


def test_video_streams_frames_with_their_annotations(tmp_path):
    path = make_video(tmp_path / "v")
    ds = markerbench.get_dataset(f"video:{path}")
    assert isinstance(ds, VideoDataset) and ds.image_shape == (H, W) and ds.frame_count == N_FRAMES
    assert (ds.size("train"), ds.size("tune"), ds.size("test")) == (0, 3, 7)  # first 25 % of 10 annotated frames
    frames = []
    for split in ("tune", "test"):
        for chunk in ds.iter_chunks(split, 100, chunk_size=2):
            assert chunk.images.shape[1:] == (H, W) and chunk.images.dtype == np.uint8 and len(chunk) <= 2
            for s in chunk.samples():
                frames.append(s.meta["frame"])
                for x, y in s.points:  # the truth sits on the (MJPG-blurred) dot
                    assert s.image[int(y), int(x)] > 150
    assert frames == list(range(10))  # contiguous: tune is 0..2, test 3..9
    nine = list(ds.samples("test", 7))[-1]
    assert nine.meta["frame"] == 9 and nine.points.shape == (0, 2)
    assert next(ds.iter_chunks("tune", 1)).ids is None  # the CSV has no id column
    negative = markerbench.get_dataset(f"video:{path}", unannotated="negative")
    assert sum(negative.size(s) for s in ("tune", "test")) == N_FRAMES
    assert ds.describe()["frame_count"] == N_FRAMES and ds.describe()["kind"] == "video"


def test_video_validation(tmp_path):
    path = make_video(tmp_path / "v")
    with (path.with_suffix(".csv")).open("a") as f:
        f.write("40,1,1\n3,x,1\n")
    with pytest.raises(DatasetError, match=r"clip.csv line 21: frame 40 is out of range: the video has 12 frames"):
        VideoDataset(path=str(path), strict=True)
    ds = VideoDataset(path=str(path))
    assert len(ds.problems) == 2 and "line 22: x='x' is not a number" in ds.problems[1]
    assert ds.skipped_samples == 2 and ds.size("tune") + ds.size("test") == 9  # frame 3 dropped
    with pytest.raises(DatasetError, match="does not exist"):
        VideoDataset(path=str(tmp_path / "nope.avi"))
    (tmp_path / "v" / "junk.avi").write_bytes(b"not a video")
    (tmp_path / "v" / "junk.csv").write_text("frame,x,y\n")
    with pytest.raises(DatasetError, match="cannot open|cannot decode"):
        VideoDataset(path=str(tmp_path / "v" / "junk.avi"))


# -- registry, datasets/real/, CLI ------------------------------------------------------------------

def test_prefix_resolves_through_the_registry(tmp_path, capsys):
    from markerbench.commands.cli import main

    root = make_folder(tmp_path / "d")
    reg = build_registry(load_entrypoints=False)
    assert reg.dataset_entry(f"folder:{root}").cls is FolderDataset
    assert reg.dataset_entry("video:/x.avi").cls is VideoDataset
    ds = reg.build_dataset(f"folder:{root}", strict=True)
    assert ds.config["path"] == str(root.resolve())
    with pytest.raises(UsageError, match="path given twice"):
        reg.build_dataset(f"folder:{root}", path="/elsewhere")
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "folder:DIR" in out and "video:FILE" in out


def test_real_datasets_are_registered_by_name(tmp_path, monkeypatch):
    data = tmp_path / "datasets"
    make_folder(data / "real" / "board", meta={"name": "real-test-board", "version": "2", "licence": "CC-BY-4.0"})
    (data / "real" / "broken").mkdir()
    (data / "real" / "broken" / "dataset.json").write_text("{oops")
    (data / "real" / "noname").mkdir()
    (data / "real" / "noname" / "dataset.json").write_text("{}")
    monkeypatch.setenv("MARKERBENCH_DATA", str(data))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        reg = build_registry(load_entrypoints=False)
    assert {"real-test-board", "folder", "video", "synthetic-easy"} <= set(reg.datasets)
    assert any("broken" in str(w.message) for w in caught) and any("noname" in str(w.message) for w in caught)
    entry = reg.dataset_entry("real-test-board")
    assert entry.cls.version == "2" and "path" not in entry.cls.options
    ds = reg.build_dataset("real-test-board")
    assert ds.version == "2" and ds.size("tune") + ds.size("test") == 9
    d = ds.describe()
    assert d["name"] == "real-test-board" and d["licence"] == "CC-BY-4.0" and "path" not in d["options"]
    assert [c.name for c in real_dataset_classes(tmp_path / "absent")] == []


def test_cli_strict_on_a_broken_folder_exits_2(registry, tmp_path, capsys):
    from markerbench.commands.cli import main

    root = make_folder(tmp_path / "d")
    _edit_csv(root, 3, "img0.png,abc,12,1")
    out = tmp_path / "o"
    code = main(["run", "--dataset", f"folder:{root}", "--strict", "--no-fps", "--quiet", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "annotations.csv line 3: x='abc' is not a number" in err
    assert not (out / "results.json").exists()
    code = main(["run", "--dataset", "folder:" + str(root), "-D", "bogus=1", "--quiet", "--out", str(out)])
    assert code == 2 and "unknown option 'bogus'" in capsys.readouterr().err


# -- end to end through the frame runner ---------------------------------------------------------

class BlobCentroids(Detector):
    name = "test-blobs"
    description = "test: centroids of bright blobs"
    modes = frozenset({"frame"})

    def detect(self, image: np.ndarray) -> Detections:
        _, _, stats, centroids = cv2.connectedComponentsWithStats((image > 127).astype(np.uint8))
        return Detections(centroids[1:], stats[1:, cv2.CC_STAT_AREA].astype(float))


def test_folder_run_end_to_end(tmp_path):
    pytest.importorskip("markerbench.running.frame_runner")
    root = make_folder(tmp_path / "d", meta={"name": "dots", "reference": {"method": "drawn", "fit_residual_px": 0}})
    (root / "img7.png").write_bytes(b"broken")  # one bad image: skipped, counted, reported
    res = markerbench.run(detectors=[BlobCentroids()], dataset=f"folder:{root}", n=100, tune_n=100, fps=False,
                          out=tmp_path / "run", progress=False, bootstrap=0)
    row = res.rows[0]
    assert row["status"] == "ok", row.get("error")
    assert row["recall"] == 1.0 and row["precision"] == 1.0 and row["rmse_px"] == pytest.approx(0.0, abs=1e-9)
    doc = json.loads((tmp_path / "run" / "results.json").read_text())
    assert doc["datasets"][0]["skipped_samples"] == 1 and "img7.png" in doc["datasets"][0]["problems"][0]
    report = (tmp_path / "run" / "report.md").read_text()
    assert "1 sample skipped (see results.json `datasets[].problems`)" in report
    assert "reference positions by drawn; fit residual 0 px" in report


class OptionedBlobs(BlobCentroids):
    name = "test-optioned-blobs"
    options = {"level": Option(127, "binarisation level", type=int), "gain": Option(1.0, "unused")}


def test_dataset_json_sets_run_defaults_and_detector_options(tmp_path, monkeypatch):
    data = tmp_path / "datasets"
    make_folder(data / "real" / "tiny", meta={
        "name": "real-tiny", "dataset_options": {"tune_on_test": True},
        "detector_options": {"test-optioned-*": {"level": 100, "missing": 1, "pattern_file": "x.yml"}}})
    monkeypatch.setenv("MARKERBENCH_DATA", str(data))
    reg = build_registry(extra_plugins=[_OptionedPlugin()], load_entrypoints=False)
    ds = reg.build_dataset("real-tiny")
    assert ds.describe()["tune_on_test"] is True and ds.size("tune") == ds.size("test")
    opts = ds.detector_options()["test-optioned-*"]
    assert opts["pattern_file"] == str((data / "real" / "tiny" / "x.yml").resolve())
    res = markerbench.run(detectors="test-optioned-blobs", dataset="real-tiny", fps=False, registry=reg,
                          progress=False, bootstrap=0)
    assert res.rows[0]["options"]["level"] == 100  # the dataset's option; undeclared ones skipped
    res = markerbench.run(detectors="test-optioned-blobs", dataset="real-tiny", fps=False, registry=reg,
                          progress=False, bootstrap=0, options={"test-optioned-blobs": {"level": 90}})
    assert res.rows[0]["options"]["level"] == 90  # the user's option wins


class _OptionedPlugin:
    @hookimpl
    def register_detectors(self):
        return [OptionedBlobs]
