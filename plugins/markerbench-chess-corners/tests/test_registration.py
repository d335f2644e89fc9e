"""Registration, declared options and how they reach the library's config."""

from __future__ import annotations

import os
import tomllib

import chess_corners as cc
import pytest

import markerbench
import markerbench_chess_corners
from markerbench_chess_corners import register_detectors
from markerbench_chess_corners._library import build_config

CLASSES = {c.name: c for c in register_detectors()}
NAMES = {"chess-corners": "center_of_mass", "chess-corners-forstner": "forstner",
         "chess-corners-saddle-point": "saddle_point", "chess-corners-ml": "ml"}


def test_registered_through_the_entry_point():
    assert set(CLASSES) == set(NAMES)
    for name, refiner in NAMES.items():
        det = markerbench.get_detector(name)  # through the plugin registry, i.e. the entry point
        assert type(det) is CLASSES[name] and det.refiner == refiner


def test_pyproject_declares_the_entry_point_and_the_pin():
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with open(os.path.join(here, "pyproject.toml"), "rb") as f:
        meta = tomllib.load(f)["project"]
    assert meta["name"] == "markerbench-chess-corners"
    assert meta["entry-points"]["markerbench"] == {"chess-corners": "markerbench_chess_corners"}
    assert meta["version"] == markerbench_chess_corners.__version__
    assert "chess-corners>=1.6,<2" in meta["dependencies"]


@pytest.mark.parametrize("name", sorted(NAMES))
def test_both_modes_and_tunable_valid_options(name):
    cls = CLASSES[name]
    assert cls.modes == frozenset({"patch", "frame"}) and cls.description and not cls.oracle
    assert cls.target == "x-corner"
    for key, opt in cls.options.items():
        assert isinstance(opt, markerbench.Option), key
        assert opt.search, f"{name}.{key} has no search values"
        opt.coerce(name, key, opt.default)  # the default is valid
        for value in opt.search:
            opt.coerce(name, key, value)  # so is every value tune may try


def test_options_reach_the_library_config():
    det = markerbench.get_detector(
        "chess-corners-saddle-point", threshold="12.5", ring="broad", nms_radius=3, min_cluster_size=1,
        merge_radius=2.0, pyramid_levels=2, pyramid_min_size=64, pyramid_refinement_radius=4, upscale=2,
        refiner_radius=3, det_margin=0.01, max_offset=2.5, min_abs_det=0.0)
    cfg = build_config("saddle_point", det.config)
    assert cfg.threshold == 12.5 and cfg.merge_radius == 2.0
    assert cfg.strategy.chess.ring == cc.ChessRing.BROAD
    assert (cfg.detection.nms_radius, cfg.detection.min_cluster_size) == (3, 1)
    ms = cfg.multiscale
    assert (ms.kind, ms.levels, ms.min_size, ms.refinement_radius) == ("pyramid", 2, 64, 4)
    assert (cfg.upscale.kind, cfg.upscale.factor) == ("fixed", 2)
    ref = cfg.strategy.chess.refiner
    assert ref.kind == "saddle_point"
    assert (ref.payload.radius, ref.payload.max_offset, ref.payload.min_abs_det) == (3, 2.5, 0.0)
    assert ref.payload.det_margin == pytest.approx(0.01)
    assert cfg.orientation_method is None and cfg.uncertainty == cc.Uncertainty.OFF


def test_forstner_and_centre_of_mass_options_reach_the_library_config():
    f = build_config("forstner", markerbench.get_detector(
        "chess-corners-forstner", refiner_radius=3, min_trace=10, min_det=0, max_condition_number=200,
        max_offset=1.0).config).strategy.chess.refiner.payload
    assert (f.radius, f.min_trace, f.min_det, f.max_condition_number, f.max_offset) == (3, 10.0, 0.0, 200.0, 1.0)
    c = build_config("center_of_mass", markerbench.get_detector("chess-corners", refiner_radius=3).config)
    assert c.strategy.chess.refiner.payload.radius == 3
    assert build_config("ml", markerbench.get_detector("chess-corners-ml").config).strategy.chess.refiner.kind == "ml"


@pytest.mark.parametrize("name, pad", [("chess-corners", 9), ("chess-corners-forstner", 10),
                                       ("chess-corners-saddle-point", 9), ("chess-corners-ml", 17)])
def test_automatic_padding(name, pad):
    assert markerbench.get_detector(name).pad == pad
    assert markerbench.get_detector(name, nms_radius=4).pad == pad + 2
    assert markerbench.get_detector(name, ring="broad").pad == pad + 5
    assert markerbench.get_detector(name, upscale=2).pad == -(-pad // 2)  # library px are half as big
    assert markerbench.get_detector(name, pad=3).pad == 3
