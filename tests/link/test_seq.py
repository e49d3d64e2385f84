"""Sequence handling: each datagram used once and in order; drops told apart; sessions; the Raven's rule."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from console.link.seq import MAX_JUMP, WINDOW, SequenceWindow, Verdict, itp_check, seq_diff


def _window(first: int = 10, session: int = 1) -> SequenceWindow:
    w = SequenceWindow()
    assert w.check(session, first) is Verdict.ACCEPT
    return w


def test_in_order_is_accepted_and_a_skip_is_a_gap():
    w = _window()
    assert w.check(1, 11) is Verdict.ACCEPT and w.last_gap == 0
    assert w.check(1, 15) is Verdict.ACCEPT and w.last_gap == 3
    assert w.highest == 15


def test_a_repeat_is_a_duplicate():
    w = _window()
    w.check(1, 11)
    assert w.check(1, 11) is Verdict.DUPLICATE
    assert w.check(1, 10) is Verdict.DUPLICATE  # seen before, inside the window


def test_an_overtaken_datagram_is_out_of_order_then_a_duplicate():
    w = _window()
    w.check(1, 13)
    assert w.check(1, 12) is Verdict.OUT_OF_ORDER
    assert w.check(1, 12) is Verdict.DUPLICATE
    assert w.highest == 13  # never steps back


def test_older_than_the_window_is_late():
    w = _window(1000)
    assert w.check(1, 1000 - WINDOW) is Verdict.LATE
    assert w.check(1, 1000 - WINDOW + 1) is Verdict.OUT_OF_ORDER


def test_sequence_numbers_wrap():
    assert seq_diff(0, 0xFFFFFFFF) == 1
    assert seq_diff(0xFFFFFFFF, 0) == -1
    w = _window(0xFFFFFFFE)
    assert w.check(1, 0xFFFFFFFF) is Verdict.ACCEPT
    assert w.check(1, 0) is Verdict.ACCEPT
    assert w.check(1, 1) is Verdict.ACCEPT
    assert w.check(1, 0xFFFFFFFF) is Verdict.DUPLICATE


def test_a_new_session_takes_over_only_from_a_silent_one():
    w = _window()
    assert w.check(2, 1) is Verdict.FOREIGN_SESSION  # a second sender while the first is alive
    assert w.session == 1
    assert w.check(2, 1, peer_silent=True) is Verdict.NEW_SESSION
    assert (w.session, w.highest, w.restarts) == (2, 1, 1)
    assert w.check(1, 50) is Verdict.FOREIGN_SESSION  # the old one is now the stranger


@given(st.permutations(list(range(1, 40))), st.lists(st.integers(1, 39), max_size=20))
def test_accepted_sequences_strictly_increase_and_none_twice(order, replays):
    w = SequenceWindow()
    accepted = []
    for s in [*order, *replays]:
        if w.check(7, s).accepted:
            accepted.append(s)
    assert accepted == sorted(set(accepted))
    assert accepted[-1] == max(order)  # the newest always gets through


def test_itp_rule_follows_the_raven_network_layer():
    # src/raven/network_layer.cpp, network_process: the order of its if/else chain.
    assert itp_check(5, 0) == ("reflect", 5)
    assert itp_check(5, 6) == ("accept", 6)
    assert itp_check(5, 9) == ("gap", 9)
    assert itp_check(5, 5) == ("duplicate", 5)
    assert itp_check(5, 4) == ("out_of_order", 5)
    assert itp_check(5000, 10) == ("reset", 10)
    assert itp_check(900, 10) == ("out_of_order", 900)  # no reset below 1000
    assert itp_check(0, 1) == ("accept", 1)  # the first packet


def test_a_far_ahead_datagram_cannot_poison_a_live_window():
    """One forged datagram 2^31 ahead, while the peer is live, is refused; the genuine stream goes on. After
    a silence the window takes a real jump (the peer kept counting through an outage)."""
    w = _window(1000)
    assert w.check(1, 1000 + (1 << 31) - 1) is Verdict.FAR_AHEAD
    assert w.check(1, 1000 + MAX_JUMP + 1) is Verdict.FAR_AHEAD
    for s in range(1001, 1010):
        assert w.check(1, s) is Verdict.ACCEPT
    assert w.check(1, 1009 + MAX_JUMP) is Verdict.ACCEPT  # a burst of losses within a second: a gap
    assert w.check(1, 9000, peer_silent=True) is Verdict.ACCEPT  # after an outage: resynchronised
    assert w.check(1, 9001) is Verdict.ACCEPT
