"""Real-camera bit depths: 8-, 10-, 12- and 16-bit grey and colour files, the scaling rule
to the uint8 detectors take, the unscaled uint16 path, and what describe() says."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

import markerbench
from markerbench.datasets.folder import FolderDataset, decode_grey
from markerbench.datasets.user import SCALING_RULE, to_8bit
from markerbench.datasets.video import VideoDataset
from markerbench.detector import Detector
from markerbench.errors import DatasetError, UsageError
from markerbench.plugins import build_registry

H, W = 8, 10
# Pixel values chosen at the rounding edges: v * 255 / 65535 = v / 257
EDGES16 = np.array([0, 128, 129, 257, 32767, 65535], dtype=np.uint16)


def frame16(values: np.ndarray) -> np.ndarray:
    im = np.zeros((H, W), np.uint16)
    im[0, : len(values)] = values
    return im


def make(root: Path, images: dict[str, np.ndarray], meta: dict | None = None) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    for name, im in images.items():
        assert cv2.imwrite(str(root / name), im)
    (root / "annotations.csv").write_text("file,x,y\n" + "".join(f"{n},5,5\n" for n in images))
    if meta is not None:
        (root / "dataset.json").write_text(json.dumps(meta))
    return root


def first_row(ds, input_bit_depth: int = 8) -> dict[str, np.ndarray]:
    out = {}
    for chunk in ds.iter_chunks("test", 100, input_bit_depth=input_bit_depth):
        for s in chunk.samples():
            out[s.meta["file"]] = s.image
    return out


def test_the_rule():
    assert to_8bit(EDGES16, 16).tolist() == [0, 0, 1, 1, 127, 255]
    twelve = np.array([0, 8, 9, 2048, 4095, 4096, 65535], dtype=np.uint16)
    # 8 * 255 / 4095 = 0.498 -> 0; 9 -> 0.56 -> 1; 2048 -> 127.53 -> 128; above 4095: clipped
    assert to_8bit(twelve, 12).tolist() == [0, 0, 1, 128, 255, 255, 255]
    assert to_8bit(np.array([1023, 512], np.uint16), 10).tolist() == [255, 128]
    eight = np.array([0, 7, 255], np.uint8)
    assert to_8bit(eight, 8) is eight  # nothing to do
    assert to_8bit(np.array([255, 300], np.uint16), 8).tolist() == [255, 255]
    for bits in range(8, 17):  # every value of the depth maps to round(v * 255 / max), exactly
        v = np.arange(2**bits, dtype=np.uint16)
        expected = np.floor(v.astype(np.float64) * 255 / (2**bits - 1) + 0.5)
        assert np.array_equal(to_8bit(v, bits), expected.astype(np.uint8))


def test_16bit_grey_png_is_scaled_and_described(tmp_path):
    root = make(tmp_path / "d", {"a.png": frame16(EDGES16), "b.png": frame16(EDGES16[::-1])})
    ds = FolderDataset(path=str(root), tune_on_test=True)
    images = first_row(ds)
    assert images["a.png"].dtype == np.uint8 and images["a.png"][0, :6].tolist() == [0, 0, 1, 1, 127, 255]
    d = ds.describe()
    assert d["bit_depth"]["files_16bit"] == 2 and d["bit_depth"]["files_8bit"] == 0
    assert d["bit_depth"]["bits_in_16bit_files"] == 16 and d["bit_depth"]["from"] == "the 16-bit container"
    assert d["bit_depth"]["scaling"] == SCALING_RULE.replace("N", "16")
    assert "scaled to the 8 bits detectors take: uint8 = min(255, round(v * 255 / (2**16 - 1)))" in d["pixel_scaling"]
    json.dumps(d, allow_nan=False)


@pytest.mark.parametrize("how", ["option", "option-text", "dataset.json"])
def test_12bit_camera_in_a_16bit_container(tmp_path, how):
    values = np.array([0, 9, 2048, 4095, 5000], dtype=np.uint16)
    meta = {"bit_depth": 12} if how == "dataset.json" else None
    root = make(tmp_path / "d", {"a.png": frame16(values), "b.png": frame16(values[:4])}, meta)
    opts = {"bit_depth": 12} if how == "option" else {"bit_depth": "12"} if how == "option-text" else {}
    ds = markerbench.get_dataset(f"folder:{root}", tune_on_test=True, **opts)
    images = first_row(ds)
    assert images["a.png"][0, :5].tolist() == [0, 1, 128, 255, 255]  # 5000 > 4095: clipped
    d = ds.describe()
    assert d["bit_depth"]["bits_in_16bit_files"] == 12
    assert d["bit_depth"]["from"] == ("dataset.json bit_depth" if how == "dataset.json" else "option bit_depth")
    assert d["bit_depth"]["clipped_samples"] == 1 and d["bit_depth"]["clipped_first"] == ["a.png"]
    assert "12-bit values" in d["pixel_scaling"] and "1 image has values above 4095, clipped to 255" in \
        d["pixel_scaling"]


def test_16bit_colour_is_converted_in_its_own_depth(tmp_path):
    colour = np.zeros((H, W, 3), np.uint16)
    colour[0, 0] = (1000, 2000, 3000)  # B, G, R
    root = make(tmp_path / "d", {"c.png": colour, "d.png": colour})
    images = first_row(FolderDataset(path=str(root), tune_on_test=True, bit_depth=12))
    grey16 = cv2.cvtColor(colour, cv2.COLOR_BGR2GRAY)[0, 0]
    assert images["c.png"][0, 0] == round(float(grey16) * 255 / 4095)


def test_8bit_files_are_8bit_whatever_the_option(tmp_path):
    eight = np.zeros((H, W), np.uint8)
    eight[0, 0] = 200
    root = make(tmp_path / "d", {"e.png": eight, "s.png": frame16(np.array([4095], np.uint16))})
    ds = FolderDataset(path=str(root), tune_on_test=True, bit_depth=12)
    images = first_row(ds)
    assert images["e.png"][0, 0] == 200 and images["s.png"][0, 0] == 255
    d = ds.describe()
    assert (d["bit_depth"]["files_8bit"], d["bit_depth"]["files_16bit"]) == (1, 1)
    raw = first_row(ds, input_bit_depth=16)
    assert raw["e.png"].dtype == np.uint16 and raw["e.png"][0, 0] == 200  # promoted, not scaled
    assert raw["s.png"].dtype == np.uint16 and raw["s.png"][0, 0] == 4095  # unscaled


def test_an_8bit_dataset_says_no_scaling(tmp_path):
    eight = np.full((H, W), 9, np.uint8)
    d = FolderDataset(path=str(make(tmp_path / "d", {"a.png": eight, "b.png": eight})), tune_on_test=True).describe()
    assert d["bit_depth"]["scaling"] == "none" and "pixel_scaling" not in d


def test_bad_bit_depth_values(tmp_path):
    root = make(tmp_path / "d", {"a.png": frame16(EDGES16), "b.png": frame16(EDGES16)})
    for bad in (7, 17, "twelve", "nan"):
        with pytest.raises(UsageError, match="option bit_depth="):
            FolderDataset(path=str(root), bit_depth=bad)
    ds = FolderDataset(path=str(root), tune_on_test=True)
    with pytest.raises(UsageError, match="input_bit_depth must be one of \\[8, 16\\]"):
        next(ds.iter_chunks("test", 1, input_bit_depth=12))
    (root / "dataset.json").write_text(json.dumps({"bit_depth": 20}))
    with pytest.raises(DatasetError, match="'bit_depth' must be an integer 8..16"):
        FolderDataset(path=str(root))


def test_float_and_signed_images_are_refused_naming_the_file(tmp_path):
    root = make(tmp_path / "d", {"a.png": frame16(EDGES16), "b.png": frame16(EDGES16)})
    assert cv2.imwrite(str(root / "f.tiff"), np.full((H, W), 0.5, np.float32))
    with (root / "annotations.csv").open("a") as f:
        f.write("f.tiff,5,5\n")
    ds = FolderDataset(path=str(root), tune_on_test=True)
    assert any("f.tiff: cannot read the image (float32 pixels; markerbench takes 8- to 16-bit" in p
               for p in ds.problems)
    with pytest.raises(ValueError, match="float32 pixels"):
        decode_grey((root / "f.tiff").read_bytes())


def test_a_bad_dataset_options_default_refuses_only_that_real_dataset(tmp_path, monkeypatch):
    data = tmp_path / "datasets"
    eight = np.full((H, W), 9, np.uint8)
    make(data / "real" / "good", {"a.png": eight, "b.png": eight}, {"name": "real-good", "dataset_options":
                                                                       {"bit_depth": "12", "tune_on_test": "true"}})
    make(data / "real" / "bad", {"a.png": eight}, {"name": "real-bad", "dataset_options": {"bit_depth": 7}})
    monkeypatch.setenv("MARKERBENCH_DATA", str(data))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        reg = build_registry(load_entrypoints=False)
    assert "real-good" in reg.datasets and "folder" in reg.datasets and "real-bad" not in reg.datasets
    assert any("option bit_depth=7 must be one of" in str(w.message) and "not registered" in str(w.message)
               for w in caught)
    good = reg.datasets["real-good"].cls.options
    assert good["bit_depth"].default == 12 and good["tune_on_test"].default is True  # coerced, as -D would


class Deep(Detector):
    name = "deep"
    modes = frozenset({"frame"})
    input_bit_depth = 16


def test_detector_input_bit_depth_attribute():
    assert Detector.input_bit_depth == 8 and Deep.input_bit_depth == 16
    assert "input_bit_depth" in (Detector.__doc__ or "")


# -- 16-bit video ----------------------------------------------------------------------------

def write_ffv1_16(path: Path, frames: list[np.ndarray]) -> None:
    params = [cv2.VIDEOWRITER_PROP_DEPTH, cv2.CV_16U, cv2.VIDEOWRITER_PROP_IS_COLOR, 0]
    try:
        writer = cv2.VideoWriter(str(path), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"FFV1"), 10, (W, H), params)
    except cv2.error:
        pytest.skip("this OpenCV build cannot write 16-bit video")
    if not writer.isOpened():
        pytest.skip("this OpenCV build cannot write 16-bit FFV1 video")
    for f in frames:
        writer.write(f)
    writer.release()


def test_16bit_grey_video_is_read_unconverted_and_scaled(tmp_path):
    path = tmp_path / "cam.mkv"
    frames = [frame16(np.array([0, 2048, 4095, 100 * i], np.uint16)) for i in range(4)]
    write_ffv1_16(path, frames)
    (tmp_path / "cam.csv").write_text("frame,x,y\n" + "".join(f"{i},5,5\n" for i in range(4)))
    ds = VideoDataset(path=str(path), bit_depth=12, tune_on_test=True)
    if not ds._raw16:
        pytest.skip("this OpenCV build decodes FFV1 gray16 only to 8 bits")
    scaled = [s.image for c in ds.iter_chunks("test", 10) for s in c.samples()]
    raw = [s.image for c in ds.iter_chunks("test", 10, input_bit_depth=16) for s in c.samples()]
    assert scaled[0].dtype == np.uint8 and scaled[0][0, :3].tolist() == [0, 128, 255]
    assert len(raw) == len(frames) and all(r.dtype == np.uint16 and np.array_equal(r, f) for r, f in zip(raw, frames))
    d = ds.describe()
    assert d["bit_depth"]["files_16bit"] == len(frames) and "12-bit values" in d["pixel_scaling"]
    assert d["bit_depth"]["clipped_samples"] is None  # not checked frame by frame


def test_chunks_for_gives_16bit_detectors_the_raw_pixels(tmp_path):
    import fake_plugins

    from markerbench.detector import chunks_for

    root = make(tmp_path / "d", {"a.png": frame16(EDGES16), "b.png": frame16(EDGES16)})
    ds = FolderDataset(path=str(root), tune_on_test=True)
    deep, plain = Deep(), fake_plugins.BrightestPixel()
    assert next(chunks_for(deep, ds, "test", 1)).images.dtype == np.uint16
    assert next(chunks_for(plain, ds, "test", 1)).images.dtype == np.uint8
    dots = fake_plugins.Dots()  # a dataset without raw pixels: read as before, whatever the detector
    assert next(chunks_for(deep, dots, "test", 4, 4)).images.dtype == np.uint8
