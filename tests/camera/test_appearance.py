"""Built-in object looks, the scenario's appearances and the mote's cloud built from a look."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest

from tests.conftest import shared_dataset
from wsrn.camera import (
    LOOK_VIEWS,
    Scene,
    StereoRig,
    appearances_for,
    builtin_appearance,
    cloud_views,
    object_cloud,
    render_stereo,
)
from wsrn.camera._appearance import LOOK_MAX_SIDE_PX, _builtin_appearance
from wsrn.vision import Recognizer, VisionError
from wsrn.world import resolve_scenario

#: A smaller rig than the paper's (same field of view) keeps the tests quick.
RIG = StereoRig(width=688, height=519, f_px=666.7)
FRAME_PARAMS = {"contrast_threshold": 0.02}


@functools.lru_cache(maxsize=1)
def indoor_setup() -> tuple[object, Scene, list]:
    """The indoor scenario dressed with the built-in looks, and the first two objects' clouds for :data:`RIG`."""
    sc = resolve_scenario("indoor")
    apps = appearances_for(sc)
    clouds = [object_cloud(a, name=o.name, f_px=RIG.f_px) for a, o in zip(apps[:2], sc.objects[:2])]
    return sc, Scene.from_scenario(sc, apps, seed=0), clouds


def facing_pose(obj_xy, distance: float, bearing_deg: float, rig: StereoRig = RIG, aim_deg: float = 0.0):
    """The robot pose whose rig centre is ``distance`` from ``obj_xy`` in direction ``bearing_deg``,
    heading at the object (turned left by ``aim_deg``)."""
    b = math.radians(bearing_deg)
    heading = b + math.pi + math.radians(aim_deg)
    mid = np.asarray(obj_xy, float) + distance * np.array([math.cos(b), math.sin(b)])
    robot = mid - rig.forward_m * np.array([math.cos(heading), math.sin(heading)])
    return float(robot[0]), float(robot[1]), heading


def test_builtin_look_is_deterministic_and_shaped():
    a = builtin_appearance("box", 7, (0.3, 0.2, 0.2))
    assert builtin_appearance("box", 7, (0.3, 0.2, 0.2)) is a  # cached
    _builtin_appearance.cache_clear()
    b = builtin_appearance("box", 7, (0.3, 0.2, 0.2))
    assert b is not a and np.array_equal(a.views, b.views)
    assert a.views.shape[0] == LOOK_VIEWS and max(a.views.shape[1:3]) <= LOOK_MAX_SIDE_PX
    assert np.allclose(a.angles_deg, np.arange(72) * 5.0)
    assert a.height_m == pytest.approx(0.2) and not a.views.flags.writeable
    # black background around the object, the object's silhouette closed (its print stays opaque)
    assert a.views[:, :2].max() == 0 and a.views[:, :, :2].max() == 0
    assert all(0.2 < m.mean() < 0.9 for m in a.masks)
    # the width seen changes with the direction: face-on 0.2 m (view 0 shows the 0.2 m deep side) ...
    assert a.widths_m[0] == pytest.approx(0.2, abs=0.03) and a.widths_m[18] == pytest.approx(0.3, abs=0.03)
    # ... and the corner view is the widest
    assert a.widths_m[9] > a.widths_m[0] and a.widths_m[9] > a.widths_m[18]


def test_builtin_looks_are_distinct():
    a = builtin_appearance("a", 1)
    b = builtin_appearance("b", 2)
    assert not np.array_equal(a.views[0], b.views[0])
    diff = np.abs(a.views.astype(int) - b.views.astype(int)).mean()
    assert diff > 20
    # the four sides differ from one another
    sides = [a.views[k].astype(int) for k in (0, 18, 36, 54)]
    for i in range(4):
        for j in range(i + 1, 4):
            if sides[i].shape == sides[j].shape:
                assert np.abs(sides[i] - sides[j]).mean() > 10


def test_builtin_look_rejects_bad_sizes():
    with pytest.raises(VisionError, match="size_m"):
        builtin_appearance("x", 1, (0.3, 0.0, 0.2))
    with pytest.raises(VisionError, match="size_m"):
        builtin_appearance("x", 1, (0.3, 0.2))


def test_appearances_for_the_indoor_scenario_and_identical_objects():
    sc = resolve_scenario("indoor")
    apps = appearances_for(sc)
    assert [a.name for a in apps] == [o.name for o in sc.objects]
    assert len({id(a) for a in apps}) == len(apps)
    assert all(a.height_m == pytest.approx(o.size_m[2]) for a, o in zip(apps, sc.objects))
    # two objects of the same name are the same kind of object: the same look (SPEC's critical case)
    twin = dataclasses.replace(sc.objects[1], name=sc.objects[0].name)
    sc2 = dataclasses.replace(sc, objects=(sc.objects[0], twin, *sc.objects[2:]))
    apps2 = appearances_for(sc2)
    assert apps2[0] is apps2[1] and apps2[0] is apps[0]
    assert apps2[2] is apps[2]


def test_appearances_for_coil():
    coil = shared_dataset("coil")
    sc = resolve_scenario("indoor")
    apps = appearances_for(sc, coil)
    assert len({a.views[0].tobytes() for a in apps}) == len(apps)  # distinct COIL objects
    assert all(a.height_m == pytest.approx(o.size_m[2]) for a, o in zip(apps, sc.objects))
    with pytest.raises(VisionError, match="no such directory"):
        appearances_for(sc, coil / "missing")


def test_cloud_views_have_the_rig_pixel_size():
    app = builtin_appearance("box", 7, (0.3, 0.2, 0.2))
    views = cloud_views(app, f_px=500.0, distance_m=1.0, step_deg=20.0)
    assert len(views) == 18
    rows = np.flatnonzero(views[0].max(axis=(1, 2)) > 54)
    assert rows.size == pytest.approx(500.0 * 0.2, abs=3)  # f h / Z pixels


def test_cloud_of_a_look_recognises_it_and_not_another():
    sc, scene, clouds = indoor_setup()
    assert all(40_000 < c.nbytes <= 70_000 for c in clouds)
    assert all(c.n_views == 18 and c.distances == (1.0, 3.0, 5.0) for c in clouds)
    target = sc.objects[0]
    pose = facing_pose(target.position[:2], 1.2, 80.0)
    frame = render_stereo(scene, RIG, pose, rng=3)
    assert frame.objects and frame.objects[0].label == 0 and frame.objects[0].visible_fraction > 0.9
    # the decision the clouds record (3 inliers with NFA <= 0.1), as the robot uses it
    own = Recognizer([clouds[0]], feature_params=FRAME_PARAMS).recognize(frame.left)
    assert own.best == target.name and own.detections[0].inliers >= 6
    others = Recognizer(clouds[1:], feature_params=FRAME_PARAMS).recognize(frame.left)
    assert others.best is None
    both = Recognizer(clouds, feature_params=FRAME_PARAMS).recognize(frame.left)
    assert [d.object for d in both.detections] == [target.name]
    # and the other way round: the second object's frame
    other = sc.objects[1]
    frame = render_stereo(scene, RIG, facing_pose(other.position[:2], 1.5, -90.0), rng=4)
    assert Recognizer(clouds, feature_params=FRAME_PARAMS).recognize(frame.left).best == other.name
