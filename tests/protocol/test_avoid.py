"""The harvest's channel avoidance (wsrn.protocol._avoid): the loss estimate and the substitutes."""

from __future__ import annotations

from wsrn.protocol._avoid import ChannelAvoidance


def test_a_channel_is_avoided_once_enough_reports_show_a_loss_above_the_threshold():
    a = ChannelAvoidance(threshold=0.3, min_reports=10, discovery_channel=26)
    a.observe(21, 5, 1, 1.0)
    assert a.loss(21) == 0.8 and a.avoided == {}  # 5 reports: too few to judge
    a.observe(21, 5, 4, 2.0)
    assert a.loss(21) == 0.5 and a.avoided == {21: 2.0}
    a.observe(16, 10, 8, 3.0)  # 0.2: kept
    a.observe(26, 50, 0, 4.0)  # the discovery channel is never avoided
    assert set(a.avoided) == {21} and a.loss(11) is None


def test_avoided_channels_are_replaced_by_wifi_free_ones_keeping_k_channels_and_repeats():
    a = ChannelAvoidance(threshold=0.3, min_reports=1, discovery_channel=26)
    seq = (26, 26, 21, 21, 16, 16, 11, 11)  # k = 4, repeats = 2
    assert a.plan(seq) == seq
    for c in (21, 16, 11):
        a.observe(c, 10, 2, 1.0)
    out = a.plan(seq)
    assert out == (26, 26, 25, 25, 20, 20, 15, 15)  # the channels outside Wi-Fi 1, 6 and 11
    a.observe(25, 10, 1, 2.0)  # 25 turns out bad too: the next substitute, farthest from the avoided
    out = a.plan(seq)
    assert 25 not in out and len(set(out)) == 4 and out[:2] == (26, 26)
    assert not set(out) & set(a.avoided)


def test_substitutes_prefer_the_lowest_estimated_loss():
    a = ChannelAvoidance(threshold=0.3, min_reports=1, discovery_channel=26)
    for c, got in ((15, 8), (20, 10), (25, 9)):  # heard on before: 20 is the best
        a.observe(c, 10, got, 0.5)
    a.observe(11, 10, 0, 1.0)
    assert a.plan((26, 11)) == (26, 20)
    s = a.summary()
    assert s["avoided"] == [{"channel": 11, "at_s": 1.0}] and s["loss_by_channel"]["11"] == 1.0
