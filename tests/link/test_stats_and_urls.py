"""Link statistics (round trip, loss) and device URLs."""

from __future__ import annotations

import pytest

from console.link import parse_link_url
from console.link.stats import LOSS_GRACE_NS, LinkStats

MS = 1_000_000


def test_round_trip_percentiles_over_the_last_second():
    s = LinkStats()
    now = 10_000 * MS
    for i in range(100):
        s.on_send(i + 1, now - 500 * MS + i * MS)
        s.on_reply(i + 1, now - 500 * MS + i * MS, now - 500 * MS + i * MS + (i + 1) * 10_000)  # 10..1000 us
    p50, p99, worst = s.rtt_percentiles_ms(now)
    assert p50 == pytest.approx(0.505, abs=0.01) and p99 == pytest.approx(0.99, abs=0.01) and worst == 1.0
    assert s.rtt_percentiles_ms(now + 2000 * MS) == (None, None, None)  # all older than the window


def test_a_clock_step_is_not_a_round_trip():
    s = LinkStats()
    assert s.on_reply(1, 5 * MS, 4 * MS) is None
    assert s.on_reply(1, 0, 4 * MS) is None


def test_round_trip_loss_counts_unanswered_commands_past_the_grace():
    s = LinkStats()
    now = 5000 * MS
    for i in range(200):
        t = now - 600 * MS + i * MS
        s.on_send(i + 1, t)
        if i % 4:
            s.on_reply(i + 1, t, t + MS // 10)
    assert s.round_trip_loss(now) == pytest.approx(0.25, abs=0.01)
    s2 = LinkStats()
    s2.on_send(1, now - LOSS_GRACE_NS // 2)  # still in flight
    assert s2.round_trip_loss(now) is None


def test_receive_loss_from_sequence_gaps():
    s = LinkStats()
    now = 5000 * MS
    for k, seq in enumerate(range(1, 101)):
        if seq % 10:
            s.on_receive(seq, now - 100 * MS + k * MS)
    assert s.receive_loss(now) == pytest.approx(0.10, abs=0.011)


@pytest.mark.parametrize(
    ("text", "scheme", "host", "port", "arm", "bind", "feedback"),
    [
        ("udp://127.0.0.1:5005", "udp", "127.0.0.1", 5005, 0, 0, True),
        ("itp://10.0.0.2:36000?arm=1&bind=36000", "itp", "10.0.0.2", 36000, 1, 36000, True),
        ("itp://raven:36000?feedback=none", "itp", "raven", 36000, 0, 0, False),
    ],
)
def test_good_urls(text, scheme, host, port, arm, bind, feedback):
    u = parse_link_url(text)
    got = (u.scheme, u.host, u.port, u.arm, u.bind_port, u.feedback)
    assert got == (scheme, host, port, arm, bind, feedback)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("tcp://h:1", "expected sim"),
        ("udp://h", "needs a host and a port"),
        ("udp://h:0", "port 0"),
        ("udp://h:99999", "out of range"),
        ("udp://h:1?arm=1", "unknown option arm"),
        ("itp://h:1?arm=2", "arm must be 0 or 1"),
        ("itp://h:1?feedback=maybe", "feedback"),
        ("udp://h:1/x", "unexpected path"),
    ],
)
def test_bad_urls_say_why(text, message):
    with pytest.raises(ValueError, match=message):
        parse_link_url(text)


def test_sim_is_the_default_device():
    assert parse_link_url("sim").scheme == "sim"
