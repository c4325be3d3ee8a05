"""The channel model against closed forms and an independent real-space ray tracer."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

import wsrn.radio._channel as channel_mod
from wsrn.errors import RadioError
from wsrn.radio._channel import (
    BAND_CENTRE_HZ,
    CHANNELS,
    SPEED_OF_LIGHT_M_S,
    ChannelModel,
    channel_frequency_hz,
    fresnel_coefficients,
)
from wsrn.world import (
    MATERIALS,
    Environment,
    Obstacle,
    RadioParams,
    Robot,
    Scenario,
    builtin_scenario,
)

ROBOT = Robot(start=(0.5, 0.5, 0.0), stations=((1.0, 1.0),))


def room(
    size=(10.0, 4.0, 3.0),
    walls="concrete",
    floor="concrete",
    ceiling="ceiling_board",
    obstacles=(),
    **radio,
) -> Scenario:
    radio = {"shadowing_sigma_db": 0.0, **radio}
    return Scenario(
        name="t",
        environment=Environment("room", size, walls, floor, ceiling),
        objects=(),
        robot=ROBOT,
        radio=RadioParams(**radio),
        obstacles=obstacles,
    )


def open_ground(floor="medium_dry_ground", obstacles=(), **radio) -> Scenario:
    radio = {"shadowing_sigma_db": 0.0, "reflection_order": 1, **radio}
    return Scenario(
        name="t",
        environment=Environment("open", (400.0, 20.0, 10.0), floor=floor),
        objects=(),
        robot=ROBOT,
        radio=RadioParams(**radio),
        obstacles=obstacles,
    )


def random_points(rng, n, size=(10.0, 4.0, 3.0), z=(0.3, 1.2)):
    return np.c_[
        rng.uniform(0.2, size[0] - 0.2, n), rng.uniform(0.2, size[1] - 0.2, n), rng.uniform(*z, n)
    ]


# -- channels -------------------------------------------------------------------------------
def test_channel_frequencies():
    assert channel_frequency_hz(11) == 2405e6
    assert channel_frequency_hz(26) == 2480e6
    np.testing.assert_allclose(
        channel_frequency_hz(np.array(CHANNELS)), 2405e6 + 5e6 * np.arange(16)
    )
    assert CHANNELS == tuple(range(11, 27))


@pytest.mark.parametrize("bad", [10, 27, 11.5, -1, "x", [11, 30]])
def test_channel_outside_band_is_an_error(bad):
    with pytest.raises(RadioError):
        channel_frequency_hz(bad)


# -- Fresnel --------------------------------------------------------------------------------
def test_fresnel_limits():
    eps = np.array([5.24 - 0.7j, 2.0, 15.0 - 3j])
    te, tm = fresnel_coefficients(eps, 1.0)
    np.testing.assert_allclose(te, (1 - np.sqrt(eps)) / (1 + np.sqrt(eps)))
    np.testing.assert_allclose(tm, -te)  # normal incidence: only the sign convention differs
    te, tm = fresnel_coefficients(eps, 0.0)  # grazing
    np.testing.assert_allclose(te, -1)
    np.testing.assert_allclose(tm, -1)
    # Brewster angle of a lossless dielectric: tan(theta_B) = sqrt(eps).
    cos_b = np.cos(np.arctan(np.sqrt(4.0)))
    assert abs(fresnel_coefficients(4.0, cos_b)[1]) < 1e-12
    # A good conductor: TE -> -1, TM -> +1 (image theory).
    te, tm = fresnel_coefficients(MATERIALS["metal"].complex_permittivity(2.44e9), 0.7)
    assert abs(te + 1) < 1e-3 and abs(tm - 1) < 1e-3
    # Passive: |Gamma| <= 1 everywhere.
    c = np.linspace(0, 1, 101)
    for m in MATERIALS.values():
        te, tm = fresnel_coefficients(m.complex_permittivity(BAND_CENTRE_HZ), c)
        assert np.all(np.abs(te) <= 1 + 1e-12) and np.all(np.abs(tm) <= 1 + 1e-12)


# -- image sources --------------------------------------------------------------------------
def test_first_order_images_of_a_box_by_hand():
    cm = ChannelModel(room(reflection_order=1), seed=0)
    idx, pos = cm.image_sources([1.0, 2.0, 0.5])
    got = {tuple(i): tuple(np.round(p, 9)) for i, p in zip(idx, pos, strict=True)}
    assert got == {
        (0, 0, 0): (1.0, 2.0, 0.5),
        (-1, 0, 0): (-1.0, 2.0, 0.5),  # wall x = 0
        (1, 0, 0): (19.0, 2.0, 0.5),  # wall x = 10
        (0, -1, 0): (1.0, -2.0, 0.5),  # wall y = 0
        (0, 1, 0): (1.0, 6.0, 0.5),  # wall y = 4
        (0, 0, -1): (1.0, 2.0, -0.5),  # floor
        (0, 0, 1): (1.0, 2.0, 5.5),  # ceiling z = 3
    }


@pytest.mark.parametrize(("order", "count"), [(0, 1), (1, 7), (2, 25), (3, 63), (4, 129)])
def test_image_count(order, count):
    idx, _ = ChannelModel(room(reflection_order=order), seed=0).image_sources([1, 1, 1])
    assert len(idx) == count
    assert np.all(np.abs(idx).sum(axis=1) <= order)
    assert len({tuple(i) for i in idx}) == count


def test_second_order_image_positions():
    _, pos = ChannelModel(room(reflection_order=2), seed=0).image_sources([1.0, 2.0, 0.5])
    idx, _ = ChannelModel(room(reflection_order=2), seed=0).image_sources([1.0, 2.0, 0.5])
    table = {tuple(i): p for i, p in zip(idx, pos, strict=True)}
    np.testing.assert_allclose(table[(-2, 0, 0)], [-20 + 1, 2, 0.5])  # x=10 then x=0 walls
    np.testing.assert_allclose(table[(2, 0, 0)], [20 + 1, 2, 0.5])
    np.testing.assert_allclose(table[(0, 0, 2)], [1, 2, 6 + 0.5])  # floor then ceiling
    np.testing.assert_allclose(table[(1, -1, 0)], [19, -2, 0.5])


def test_open_ground_has_only_the_ground_image():
    idx, pos = ChannelModel(open_ground(reflection_order=3), seed=0).image_sources([1.0, 2.0, 0.3])
    assert [tuple(i) for i in idx] == [(0, 0, 0), (0, 0, -1)]
    np.testing.assert_allclose(pos[1], [1.0, 2.0, -0.3])


# -- closed forms ---------------------------------------------------------------------------
def _two_ray(d, h1, h2, gamma, f):
    l0 = np.hypot(d, h1 - h2)
    l1 = np.hypot(d, h1 + h2)
    k = 2 * np.pi * f / SPEED_OF_LIGHT_M_S
    return 20 * np.log10(np.abs(1 + gamma * (l0 / l1) * np.exp(-1j * k * (l1 - l0))))


def test_two_ray_with_a_perfect_reflector_matches_the_textbook(monkeypatch):
    def minus_one(eps, cos_theta):
        shape = np.broadcast(np.asarray(eps), np.asarray(cos_theta)).shape
        return np.full(shape, -1.0 + 0j), np.full(shape, -1.0 + 0j)

    monkeypatch.setattr(channel_mod, "fresnel_coefficients", minus_one)
    cm = ChannelModel(open_ground(), seed=0)
    tx = np.array([1.0, 10.0, 0.3])
    d = np.array([0.5, 1.0, 2.0, 3.7, 8.0, 20.0, 60.0])
    rx = np.c_[1.0 + d, np.full_like(d, 10.0), np.full_like(d, 0.4)]
    got = cm.multipath_gain_db(tx, rx, CHANNELS)
    want = np.array([_two_ray(d, 0.3, 0.4, -1.0, channel_frequency_hz(c)) for c in CHANNELS])
    np.testing.assert_allclose(got, want, atol=1e-4)
    # Far beyond the crossover 4 pi h1 h2 / lambda, the d^-4 law: |1 - e^{-jk 2 h1 h2 / d}|^2.
    lam = SPEED_OF_LIGHT_M_S / channel_frequency_hz(11)
    far = cm.multipath_gain_db(tx, np.array([[301.0, 10.0, 0.4]]), [11])[0, 0]
    assert far == pytest.approx(20 * np.log10(4 * np.pi * 0.3 * 0.4 / (lam * 300.0)), abs=0.05)


def test_real_ground_tends_to_the_perfect_reflector_at_grazing_incidence():
    cm = ChannelModel(open_ground(floor="wet_ground"), seed=0)
    tx = np.array([1.0, 10.0, 0.3])
    rx = np.array([[391.0, 10.0, 0.4]])
    got = cm.multipath_gain_db(tx, rx, [18])[0, 0]
    want = _two_ray(390.0, 0.3, 0.4, -1.0, channel_frequency_hz(18))
    assert abs(got - want) < 1.5  # Gamma_TM = -0.9 here; -1 only in the limit
    assert got < -20  # deep in the d^-4 regime


def test_direct_ray_only_gives_free_space():
    cm = ChannelModel(room(reflection_order=0), seed=0)
    rng = np.random.default_rng(1)
    tx, rx = random_points(rng, 1)[0], random_points(rng, 20)
    np.testing.assert_array_equal(cm.multipath_gain_db(tx, rx, CHANNELS), 0.0)
    d = np.linalg.norm(rx - tx, axis=1)
    np.testing.assert_allclose(cm.path_gain_db(tx, rx, [11])[0], -40.2 - 19.0 * np.log10(d))


def test_metal_box_is_the_scalar_image_method():
    """PEC everywhere: each image is the source dipole mirrored, sign (-1)^(walls hit)."""
    cm = ChannelModel(
        room(walls="metal", floor="metal", ceiling="metal", reflection_order=2), seed=0
    )
    rng = np.random.default_rng(2)
    tx, rx = random_points(rng, 1)[0], random_points(rng, 8)
    idx, img = cm.image_sources(tx)
    got = cm.multipath_gain_db(tx, rx, CHANNELS)
    for j, f in enumerate(channel_frequency_hz(np.array(CHANNELS))):
        k = 2 * np.pi * f / SPEED_OF_LIGHT_M_S
        l_r = np.linalg.norm(rx[None] - img[:, None], axis=2)  # (R, M)
        sign = (-1.0) ** (np.abs(idx[:, 0]) + np.abs(idx[:, 1]))
        h = np.sum(sign[:, None] * (l_r[0] / l_r) * np.exp(-1j * k * (l_r - l_r[0])), axis=0)
        np.testing.assert_allclose(
            got[j], 20 * np.log10(np.abs(h)), atol=0.02
        )  # |Gamma| = 1 - 3e-4


# -- an independent reference: real-space ray tracing with vector fields ---------------------
def _fresnel(eps, cos_i):
    root = np.sqrt(eps - (1 - cos_i**2))
    return (cos_i - root) / (cos_i + root), (eps * cos_i - root) / (eps * cos_i + root)


def _unit(v):
    return v / np.linalg.norm(v)


def _theta_hat(k):
    return _unit(np.array([0.0, 0.0, 1.0]) - k[2] * k)


def _trace(tx, rx, size, eps_by_plane, order, freq):
    """Sum of all specular paths with <= ``order`` reflections, relative to the direct ray.

    Enumerates plane sequences, finds the reflection points by the recursive image method,
    keeps the paths whose points lie on the faces, and reflects the electric field vector at
    each: ``E_r = G_TE (E.s) s + G_TM M(E_TM)``, ``M`` the image-dipole map (tangential part
    reversed, normal part kept).
    """
    planes = [(a, c) for a in range(3) for c in (0.0, size[a])]
    k0 = 2 * np.pi * freq / SPEED_OF_LIGHT_M_S
    l0 = np.linalg.norm(rx - tx)
    total = 0j
    n_paths = 0
    for n in range(order + 1):
        for seq in itertools.product(range(6), repeat=n):
            if any(a == b for a, b in itertools.pairwise(seq)):
                continue
            images = [tx]
            for p in seq:
                a, c = planes[p]
                q = images[-1].copy()
                q[a] = 2 * c - q[a]
                images.append(q)
            pts, target, ok = [], rx, True
            for j in reversed(range(n)):
                a, c = planes[seq[j]]
                src = images[j + 1]
                t = (c - src[a]) / (target[a] - src[a])
                pt = src + t * (target - src)
                if not (0 < t < 1 and np.all(pt >= -1e-9) and np.all(pt <= np.array(size) + 1e-9)):
                    ok = False
                    break
                pts.insert(0, pt)
                target = pt
            if not ok:
                continue
            verts = [tx, *pts, rx]
            k = _unit(verts[1] - verts[0])
            field = _theta_hat(k)
            for j, p in enumerate(seq):
                a, _ = planes[p]
                normal = np.eye(3)[a]
                s = np.cross(k, normal)
                s = (
                    _unit(s)
                    if np.linalg.norm(s) > 1e-12
                    else _unit(np.cross(k, np.eye(3)[(a + 1) % 3]))
                )
                g_te, g_tm = _fresnel(eps_by_plane[p], abs(k[a]))
                e_te = (field @ s) * s
                e_tm = field - e_te
                field = g_te * e_te + g_tm * (2 * (e_tm @ normal) * normal - e_tm)
                k = _unit(verts[j + 2] - verts[j + 1])
            length = sum(np.linalg.norm(b - a) for a, b in itertools.pairwise(verts))
            total += (field @ _theta_hat(k)) * (l0 / length) * np.exp(-1j * k0 * (length - l0))
            n_paths += 1
    return total, n_paths


@pytest.mark.parametrize("order", [1, 2, 3])
def test_polarimetric_image_method_matches_real_space_ray_tracing(order):
    size = (6.0, 4.5, 2.8)
    mats = {"walls": "brick", "floor": "concrete", "ceiling": "glass"}
    cm = ChannelModel(room(size, **mats, reflection_order=order), seed=0)
    eps = {m: MATERIALS[v].complex_permittivity(BAND_CENTRE_HZ) for m, v in mats.items()}
    eps_by_plane = [eps["walls"]] * 4 + [eps["floor"], eps["ceiling"]]
    rng = np.random.default_rng(3)
    # (With the same antenna at both ends the co-polar sum is symmetric under reversing the
    # order of the reflections, so only order >= 3 checks that they are applied in sequence.)
    for _ in range(4 if order < 3 else 2):
        tx = random_points(rng, 1, size, (0.2, 2.6))[0]
        rx = random_points(rng, 3, size, (0.2, 2.6))
        got = cm.multipath_gain_db(tx, rx, [11, 19, 26])
        for m in range(len(rx)):
            for j, ch in enumerate([11, 19, 26]):
                h, n_paths = _trace(tx, rx[m], size, eps_by_plane, order, channel_frequency_hz(ch))
                assert n_paths == {1: 7, 2: 25, 3: 63}[order]
                assert got[j, m] == pytest.approx(20 * np.log10(abs(h)), abs=1e-3)


# -- properties ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def indoor_model():
    return ChannelModel(builtin_scenario("indoor"), seed=7)


def test_reciprocity(indoor_model):
    rng = np.random.default_rng(4)
    p, q = random_points(rng, 30), random_points(rng, 30)
    for a, b in zip(p, q, strict=True):
        ab = indoor_model.path_gain_db(a, b, CHANNELS)
        ba = indoor_model.path_gain_db(b, a, CHANNELS)
        np.testing.assert_allclose(ab, ba, atol=1e-4)  # float32 phases: ~1e-6 dB, more in a null


def test_deterministic_and_seeded():
    sc = builtin_scenario("indoor")
    rng = np.random.default_rng(5)
    tx, rx = random_points(rng, 1)[0], random_points(rng, 10)
    a = ChannelModel(sc, seed=3).path_gain_db(tx, rx, CHANNELS)
    np.testing.assert_array_equal(a, ChannelModel(sc, seed=3).path_gain_db(tx, rx, CHANNELS))
    other = ChannelModel(sc, seed=4)
    assert np.abs(other.path_gain_db(tx, rx, CHANNELS) - a).max() > 0.5  # a new shadowing field
    # The specular rays are the room's geometry: the same for every seed ...
    spec = sc.with_radio(diffuse_paths=0)
    np.testing.assert_allclose(
        ChannelModel(spec, 4).multipath_gain_db(tx, rx, CHANNELS),
        ChannelModel(spec, 3).multipath_gain_db(tx, rx, CHANNELS),
    )
    # ... the diffuse paths (clutter) are a new realisation with each seed.
    assert np.abs(
        other.multipath_gain_db(tx, rx, CHANNELS) - ChannelModel(sc, 3).multipath_gain_db(tx, rx, CHANNELS)
    ).max() > 0.5


def test_components_add_up(indoor_model):
    rng = np.random.default_rng(6)
    tx, rx = random_points(rng, 1)[0], random_points(rng, 15)
    parts = sum(
        f(tx, rx, CHANNELS)
        for f in (
            indoor_model.log_distance_gain_db,
            indoor_model.multipath_gain_db,
            indoor_model.blockage_db,
            indoor_model.shadowing_db,
        )
    )
    np.testing.assert_allclose(indoor_model.path_gain_db(tx, rx, CHANNELS), parts, atol=1e-9)
    np.testing.assert_allclose(indoor_model.mean_gain_db(tx, rx), parts.mean(axis=0), atol=1e-9)


def test_multipath_is_frequency_and_position_selective_shadowing_is_not(indoor_model):
    rng = np.random.default_rng(8)
    tx, rx = random_points(rng, 1)[0], random_points(rng, 60)
    mp = indoor_model.multipath_gain_db(tx, rx, CHANNELS)
    sh = indoor_model.shadowing_db(tx, rx, CHANNELS)
    assert np.median(mp.max(axis=0) - mp.min(axis=0)) > 3.0  # several dB across channels
    np.testing.assert_array_equal(sh, np.broadcast_to(sh[0], sh.shape))  # flat in frequency
    # A few cm of displacement (a quarter wavelength).
    step = rng.normal(size=rx.shape)
    moved = rx + 0.03 * step / np.linalg.norm(step, axis=1, keepdims=True)
    d_mp = np.abs(indoor_model.multipath_gain_db(tx, moved, [18]) - mp[18 - 11])
    d_sh = np.abs(indoor_model.shadowing_db(tx, moved, [18]) - sh[0])
    assert np.median(d_mp) > 0.7 and np.percentile(d_mp, 90) > 2.0
    assert d_sh.max() < 0.5


def test_shadowing_statistics():
    sc = room(reflection_order=0, shadowing_sigma_db=4.0, shadowing_corr_m=1.5)  # fast geometry
    rng = np.random.default_rng(9)
    p, q = random_points(rng, 150), random_points(rng, 150)
    dp = rng.normal(size=p.shape)
    p_near = p + 0.05 * dp / np.linalg.norm(dp, axis=1, keepdims=True)
    far = p + np.array([0.0, 0.0, 9.0])  # both ends 9 m (6 Lc) away
    far_q = q + np.array([0.0, 0.0, 9.0])
    vals, near, other = [], [], []
    for seed in range(12):
        cm = ChannelModel(sc, seed)
        vals.append([cm.shadowing_db(a, b, [11])[0, 0] for a, b in zip(p, q, strict=True)])
        near.append([cm.shadowing_db(a, b, [11])[0, 0] for a, b in zip(p_near, q, strict=True)])
        other.append([cm.shadowing_db(a, b, [11])[0, 0] for a, b in zip(far, far_q, strict=True)])
    vals, near, other = map(np.ravel, (vals, near, other))
    assert vals.std() == pytest.approx(4.0, rel=0.1)
    assert abs(vals.mean()) < 0.4
    assert np.corrcoef(vals, near)[0, 1] > 0.99  # 5 cm: exp(-(0.05/1.5)^2) = 0.999
    assert abs(np.corrcoef(vals, other)[0, 1]) < 0.1
    # Short links are not special: variance sigma^2 whatever the length.
    cm = ChannelModel(sc, 0)
    short = np.array(
        [cm.shadowing_db(a, a + [0.2, 0, 0], [11])[0, 0] for a in random_points(rng, 400)]
    )
    assert short.std() == pytest.approx(4.0, rel=0.2)


def test_channel_averaging_removes_multipath_but_not_shadowing():
    sc = builtin_scenario("indoor")
    cm = ChannelModel(sc, seed=11)
    rng = np.random.default_rng(12)
    res1, res16, sh1, sh16, mp1, mp16 = [], [], [], [], [], []
    for _ in range(40):
        tx, rx = random_points(rng, 1)[0], random_points(rng, 25)
        g = cm.path_gain_db(tx, rx, CHANNELS) - cm.log_distance_gain_db(tx, rx, CHANNELS)
        sh = cm.shadowing_db(tx, rx, CHANNELS)
        mp = cm.multipath_gain_db(tx, rx, CHANNELS)
        res1.append(g[0])
        res16.append(g.mean(axis=0))
        sh1.append(sh[0])
        sh16.append(sh.mean(axis=0))
        mp1.append(mp[0])
        mp16.append(mp.mean(axis=0))
    res1, res16, sh1, sh16, mp1, mp16 = map(np.concatenate, (res1, res16, sh1, sh16, mp1, mp16))
    assert mp16.std() < 0.85 * mp1.std()
    assert res16.std() < res1.std() - 0.4
    np.testing.assert_allclose(sh16, sh1)  # averaging does nothing to the shadowing


def test_blockage_of_the_direct_ray(indoor_model):
    # Through the metal cabinet (x 6.2-6.8, y 0-0.6, z 0-1.8, 12 dB) and beside it.
    got = indoor_model.blockage_db([5.5, 0.3, 1.0], [[7.5, 0.3, 1.0], [7.5, 2.5, 1.0]], [11])
    np.testing.assert_allclose(got, [[-12.0, 0.0]])


def test_obstacles_attenuate_reflected_rays_too():
    # A tall absorber under the midpoint of a two-ray link kills the ground bounce only.
    absorber = Obstacle("absorber", (9.0, 9.0, 0.0), (11.0, 11.0, 0.05), loss_db=200.0)
    tx, rx = np.array([5.0, 10.0, 0.3]), np.array([[15.0, 10.0, 0.3]])
    free = ChannelModel(open_ground(), seed=0).multipath_gain_db(tx, rx, CHANNELS)
    blocked = ChannelModel(open_ground(obstacles=(absorber,)), seed=0)
    assert np.abs(free).max() > 0.3
    np.testing.assert_allclose(blocked.multipath_gain_db(tx, rx, CHANNELS), 0.0, atol=1e-6)
    np.testing.assert_allclose(blocked.blockage_db(tx, rx, [11]), 0.0)


def test_incremental_cache_matches_a_fresh_model():
    sc = builtin_scenario("indoor")
    cached, fresh = ChannelModel(sc, 2), ChannelModel(sc, 2, cache_size=0)
    rng = np.random.default_rng(13)
    tx, rx = random_points(rng, 1)[0], random_points(rng, 12)
    np.testing.assert_array_equal(
        cached.path_gain_db(tx, rx, CHANNELS), fresh.path_gain_db(tx, rx, CHANNELS)
    )
    rx2 = rx.copy()
    rx2[3] += [0.5, -0.2, 0.1]
    np.testing.assert_allclose(
        cached.path_gain_db(tx, rx2, [12, 20]), fresh.path_gain_db(tx, rx2, [12, 20]), atol=1e-9
    )
    np.testing.assert_allclose(
        cached.path_gain_db(tx, rx, [26]), fresh.path_gain_db(tx, rx, [26]), atol=1e-9
    )


def test_coincident_points_and_bad_input(indoor_model):
    tx = np.array([2.0, 2.0, 1.0])
    g = indoor_model.path_gain_db(tx, np.array([tx, [3.0, 2.0, 1.0], [2.0, 2.0, 2.5]]), CHANNELS)
    assert np.all(np.isfinite(g))
    with pytest.raises(RadioError):
        indoor_model.path_gain_db([1, 2], [[1, 2, 3]], [11])
    with pytest.raises(RadioError):
        indoor_model.path_gain_db(tx, [[1, 2]], [11])
    with pytest.raises(RadioError):
        indoor_model.path_gain_db(tx, [[1, 2, 3]], [28])
    assert indoor_model.path_gain_db(tx, [3.0, 2.0, 1.0], 11).shape == (1, 1)


def test_broadcast_to_many_receivers_equals_one_by_one():
    """One sender to 200 receivers in one vectorised call (what the medium does per frame; its
    speed is in bench.sim_speed) gives exactly the per-receiver gains, on several channels."""
    sc = dataclasses.replace(builtin_scenario("indoor"))
    cm = ChannelModel(sc, 1)
    rng = np.random.default_rng(14)
    tx, rx = random_points(rng, 1)[0], random_points(rng, 200)
    many = cm.path_gain_db(tx, rx, [11, 26])
    one = np.concatenate([cm.path_gain_db(tx, rx[i : i + 1], [11, 26]) for i in range(len(rx))], axis=1)
    assert many.shape == one.shape and np.allclose(many, one, rtol=0, atol=1e-9)
