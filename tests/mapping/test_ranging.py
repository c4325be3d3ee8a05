import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wsrn.mapping import RangingError, channel_average, fit_path_loss, rssi_to_distance


def test_fit_recovers_known_parameters():
    rng = np.random.default_rng(0)
    d = rng.uniform(0.3, 8, 5000)
    p = -45.0 - 10 * 2.3 * np.log10(d) + rng.normal(0, 4.0, d.size)
    m = fit_path_loss(d, p)
    assert m.p0_dbm == pytest.approx(-45.0, abs=0.3)
    assert m.eta == pytest.approx(2.3, abs=0.05)
    assert m.sigma_db == pytest.approx(4.0, abs=0.15)


@settings(max_examples=100, deadline=None)
@given(st.floats(0.1, 50), st.floats(-80, -20), st.floats(1.2, 4.0))
def test_eq2_inverts_eq1(d, p0, eta):
    p = p0 - 10 * eta * np.log10(d)
    assert rssi_to_distance(p, p0, eta) == pytest.approx(d, rel=1e-9)


def test_fit_rejects_bad_input():
    with pytest.raises(RangingError, match="at least 3"):
        fit_path_loss([1, 2], [-40, -50])
    with pytest.raises(RangingError, match="> 0"):
        fit_path_loss([0, 1, 2], [-40, -50, -60])
    with pytest.raises(RangingError, match="differ in length"):
        fit_path_loss([1, 2, 3], [-40, -50])


def test_channel_average_ignores_missing():
    r = np.array([[-50, -54, np.nan], [np.nan, np.nan, np.nan]])
    out = channel_average(r)
    assert out[0] == -52 and np.isnan(out[1])


def test_fit_recovers_per_object_offsets():
    rng = np.random.default_rng(3)
    ids = np.array(["a", "b", "c"])[rng.integers(0, 3, 6000)]
    true_off = {"a": 3.0, "b": -1.0, "c": -2.0}
    d = rng.uniform(0.5, 8, ids.size)
    p = -45 - 20 * np.log10(d) + np.array([true_off[i] for i in ids]) + rng.normal(0, 2, ids.size)
    m = fit_path_loss(d, p, groups=ids)
    for k, v in true_off.items():
        assert m.offset(k) == pytest.approx(v, abs=0.15)
    assert m.offset("unknown") == 0.0
    assert m.distance(-45 - 20 + 3.0, key="a") == pytest.approx(10.0, rel=0.02)
    from wsrn.mapping import PathLossModel

    assert PathLossModel.from_dict(m.to_dict()) == m
    with pytest.raises(RangingError, match="invalid ranging model"):
        PathLossModel.from_dict({"eta": 2})


def test_curved_path_loss_fits_and_inverts_its_own_curve():
    from wsrn.mapping import fit_path_loss

    rng = np.random.default_rng(4)
    d = rng.uniform(0.3, 10.0, 400)
    x = np.log10(d)
    p = -43.0 - 20.0 * x + 7.0 * x**2 + rng.normal(0, 1.0, d.size)
    m = fit_path_loss(d, p, curvature=True)
    assert m.eta == pytest.approx(2.0, abs=0.1) and m.curvature_db == pytest.approx(7.0, abs=0.8)
    assert m.sigma_db == pytest.approx(1.0, abs=0.1)
    q = np.array([0.3, 0.7, 1.0, 3.0, 9.0])
    assert np.allclose(m.distance(m.rssi(q)), q, rtol=1e-9)
    # near ranges are the precise ones: the curve is steeper there
    s = m.log_range_sigma(d_m=q)
    assert np.all(np.diff(s) > 0)
    straight = fit_path_loss(d, p)
    assert straight.curvature_db == 0.0 and np.ndim(straight.log_range_sigma(d_m=q)) == 1
    assert np.allclose(straight.log_range_sigma(d_m=q), straight.log_range_sigma())
    back = type(m).from_dict(m.to_dict())
    assert (back.p0_dbm, back.eta, back.curvature_db, back.sigma_db) == (m.p0_dbm, m.eta, m.curvature_db, m.sigma_db)


def test_floor_model_fits_its_own_room_and_reads_near_links_as_precise():
    from wsrn.mapping import PathLossModel

    rng = np.random.default_rng(7)
    true = PathLossModel(-42.0, 2.4, 3.0, floor_dbm=-55.0, sigma_exponent=0.2)
    ids = np.array(["a", "b"])[rng.integers(0, 2, 4000)]
    d = np.exp(rng.uniform(np.log(0.3), np.log(10.0), ids.size))
    p = true.rssi(d) + np.where(ids == "a", 1.5, -1.5) + rng.normal(0, 1, d.size) * true.sigma_at(d)
    m = fit_path_loss(d, p, groups=ids, floor=True)
    assert m.has_floor and m.eta == pytest.approx(2.4, abs=0.15) and m.floor_dbm == pytest.approx(-55.0, abs=0.6)
    assert m.sigma_db == pytest.approx(3.0, abs=0.2) and m.sigma_exponent == pytest.approx(0.2, abs=0.05)
    assert m.offset("a") == pytest.approx(1.5, abs=0.2)
    q = np.array([0.5, 1.0, 2.0, 3.0])
    # the mean power is the power sum: above the floor, and eq. (1') inverts it there
    assert np.all(true.rssi(q) > -55.0) and np.allclose(true.distance(true.rssi(q)), q, rtol=1e-9)
    # a reading at or below the floor is read at the floor's margin, not as an infinite range
    assert np.isfinite(true.distance(-60.0)) and true.distance(-60.0) == pytest.approx(true.distance(-54.5))
    # far links (on the floor) carry little: the distance std grows much faster than d
    s = true.range_std(np.array([0.5, 1.0, 5.0]))
    assert s[0] < 0.2 and s[2] / 5.0 > 3 * s[1] / 1.0
    assert PathLossModel.from_dict(m.to_dict()) == m
    with pytest.raises(RangingError, match="two different models"):
        fit_path_loss(d, p, curvature=True, floor=True)
