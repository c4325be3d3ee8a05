"""The room's texture sets (issue 9 §5): real photographs as materials, or synthetic clutter."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from tests.conftest import SHARED_DATA
from wsrn.camera._materials import PHOTO_SOURCES, resolve_textures
from wsrn.camera._render import Lighting, ObjectAppearance, PlacedObject, Scene, StereoRig, render_stereo
from wsrn.vision._features import VisionError
from wsrn.world import builtin_scenario

RIG = StereoRig(width=160, height=120, f_px=150.0, baseline_m=0.12, height_m=0.6, forward_m=0.0)
QUIET = Lighting(noise=False)
POSE = (1.0, 1.5, 0.4)


def _photos():
    if not all((SHARED_DATA / s).is_file() for s in PHOTO_SOURCES):
        pytest.skip(f"the real photographs ({', '.join(PHOTO_SOURCES)}) are not under {SHARED_DATA}")
    return SHARED_DATA


def _app() -> ObjectAppearance:
    img = np.full((1, 64, 64, 3), 20, np.uint8)
    img[0, 8:56, 16:48] = 200
    return ObjectAppearance("card", img, np.zeros(1), 0.3)


def _scene(textures: str, seed: int = 4, texture_dir=None) -> Scene:
    sc = builtin_scenario("indoor")
    return Scene.from_scenario(sc, [_app()], seed=seed, textures=textures, texture_dir=texture_dir)


def test_photo_textures_keep_the_geometry_and_ground_truth():
    d = _photos()
    photo, synth = _scene("photo", texture_dir=d), _scene("synthetic")
    assert photo.textures == "photo" and synth.textures == "synthetic"
    a, b = (render_stereo(s, RIG, POSE, QUIET) for s in (photo, synth))
    np.testing.assert_array_equal(a.depth_left, b.depth_left)
    np.testing.assert_array_equal(a.disparity_left, b.disparity_left)
    np.testing.assert_array_equal(a.labels_left, b.labels_left)
    np.testing.assert_array_equal(a.labels_right, b.labels_right)
    assert a.truth_dict() == b.truth_dict()
    assert not np.array_equal(a.left, b.left)
    # a room's colours, not saturated clutter: walls and floor are mostly grey
    hsv_sat = lambda im: np.asarray(  # noqa: E731
        (im.max(axis=2).astype(int) - im.min(axis=2)) / np.maximum(im.max(axis=2), 1))
    bg = a.labels_left < 0
    assert np.median(hsv_sat(a.left)[bg]) < 0.25 < np.median(hsv_sat(b.left)[bg])


def test_photo_textures_are_deterministic_per_seed():
    d = _photos()
    a = render_stereo(_scene("photo", 4, d), RIG, POSE, QUIET).left
    b = render_stereo(_scene("photo", 4, d), RIG, POSE, QUIET).left
    c = render_stereo(_scene("photo", 5, d), RIG, POSE, QUIET).left
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_fallback_without_the_data_folder(tmp_path, capsys):
    synth = render_stereo(_scene("synthetic"), RIG, POSE, QUIET).left
    with pytest.warns(UserWarning, match="synthetic clutter"):
        s = _scene("photo", texture_dir=tmp_path / "absent")
    assert s.textures == "synthetic"
    np.testing.assert_array_equal(render_stereo(s, RIG, POSE, QUIET).left, synth)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert resolve_textures("auto", tmp_path / "absent2") == ("synthetic", None)
    assert "no real photographs" in capsys.readouterr().err


def test_texture_set_is_validated():
    with pytest.raises(VisionError, match="textures: must be one of"):
        Scene([PlacedObject(_app(), (1, 1, 0))], textures="marble")
    from wsrn.errors import ConfigError
    from wsrn.mission._config import RunConfig

    cfg = RunConfig().with_overrides({"camera": {"textures": "photo"}})
    assert cfg.camera.textures == "photo"
    with pytest.raises((ConfigError, ValueError), match="textures"):
        RunConfig().with_overrides({"camera": {"textures": "marble"}})


def test_with_objects_keeps_the_texture_set():
    d = _photos()
    s = _scene("photo", texture_dir=d)
    t = s.with_objects([])
    assert (t.textures, t.texture_dir, t.materials) == (s.textures, s.texture_dir, s.materials)
    assert s.materials["box1"] == "metal"  # the indoor scenario's cabinet
