"""Delayed channel: what the receiver sees under constant, changing and jittery delay and packet loss."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from console.teleop import channel as chan
from console.teleop.messages import MSG_LEN, X

N_AXES = 2


def stamped(k: int, batch: tuple[int, ...] = ()) -> np.ndarray:
    """A message whose X slot carries its send sample, so the receiver's output names its stamp."""
    msg = np.zeros((*batch, N_AXES, MSG_LEN))
    msg[..., X] = k
    return msg


def initial(batch: tuple[int, ...] = ()) -> np.ndarray:
    return stamped(-1, batch)


def run(ch: chan.Channel, n: int, batch=(), changes=None, clocks=None) -> np.ndarray:
    """Received stamps ``(n, *batch)``; ``changes`` maps a sample to a new delay; ``clocks`` collects the
    receiver's playback clock."""
    out = []
    for k in range(n):
        if changes and k in changes:
            chan.set_delay(ch, changes[k])
        rx = chan.step(ch, stamped(k, batch))
        assert rx.shape == (*batch, N_AXES, MSG_LEN)
        assert np.all(rx[..., X] == rx[..., :1, X]), "a packet is delivered whole, all axes together"
        out.append(rx[..., 0, X].copy())
        if clocks is not None:
            clocks.append(ch.clock.reshape(batch).copy())
    return np.array(out)


def test_zero_delay_delivers_the_message_just_sent():
    ch = chan.make_channel(initial(), 0)
    assert np.array_equal(run(ch, 5), np.arange(5))


@pytest.mark.parametrize("delay", [1, 7, 50])
def test_constant_delay_delivers_what_was_sent_d_samples_ago(delay):
    ch = chan.make_channel(initial(), delay)
    got = run(ch, 3 * delay + 5)
    k = np.arange(len(got))
    np.testing.assert_array_equal(got, np.where(k >= delay, k - delay, -1))


def test_delay_per_batch_item():
    delays = np.array([[0, 3], [10, 1]])
    ch = chan.make_channel(initial((2, 2)), delays)
    got = run(ch, 30, (2, 2))
    k = np.arange(30)[:, None, None]
    np.testing.assert_array_equal(got, np.where(k >= delays, k - delays, -1))


@pytest.mark.parametrize("uniform", [True, False])
def test_delay_growth_holds_for_the_added_samples_then_resumes(uniform):
    """Growing the delay by D repeats the last message D times, then the stream resumes one per sample."""
    batch = (2,)
    ch = chan.make_channel(initial(batch), [5, 5] if uniform else [5, 6], capacity_samples=40)
    got = run(ch, 100, batch, changes={30: [25, 25] if uniform else [25, 26]})[:, 0]
    assert np.all(np.diff(got) >= 0)
    held = np.flatnonzero(np.diff(got[29:]) == 0)
    assert len(held) == 20
    assert got[-1] == 99 - 25


@pytest.mark.parametrize("max_skip", [1, 3])
def test_delay_shrink_skips_forward_at_bounded_rate_never_back(max_skip):
    """Shrinking the delay plays the stream faster (1 + max_skip per sample) until the new delay is met."""
    ch = chan.make_channel(initial(), 40, max_skip=max_skip)
    got = run(ch, 150, changes={60: 0})
    steps = np.diff(got)
    assert np.all(steps >= 0) and np.all(steps <= 1 + max_skip)
    assert steps[60:].max() == 1 + max_skip
    catch_up = int(np.ceil(40 / max_skip))
    assert got[60 + catch_up + 2] == 60 + catch_up + 2, "at the new delay after D / max_skip samples"


def test_delay_change_beyond_capacity_is_refused():
    ch = chan.make_channel(initial(), 10)
    with pytest.raises(ValueError, match="delay must be within"):
        chan.set_delay(ch, 11)


def test_delay_ms_converts_at_the_edge_and_is_bounded():
    np.testing.assert_array_equal(chan.delay_samples_from_ms([0, 1.4, 250, 2000], 1e-3), [0, 1, 250, 2000])
    with pytest.raises(ValueError, match="delay_ms"):
        chan.delay_samples_from_ms(2001, 1e-3)
    with pytest.raises(ValueError, match="delay_ms"):
        chan.delay_samples_from_ms(-1, 1e-3)


def test_jitter_and_loss_need_an_explicit_generator():
    with pytest.raises(ValueError, match="Generator"):
        chan.make_channel(initial(), 5, loss_prob=0.1)


def test_jitter_and_loss_reproducible_with_a_seed():
    def stamps(seed):
        ch = chan.make_channel(
            initial((8,)), 10, jitter_max_samples=4, loss_prob=0.2, rng=np.random.default_rng(seed)
        )
        return run(ch, 300, (8,))

    a, b, c = stamps(1), stamps(1), stamps(2)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_lost_packet_holds_the_last_one_received():
    ch = chan.make_channel(initial((200,)), 3, loss_prob=0.3, rng=np.random.default_rng(0))
    got = run(ch, 200, (200,))
    k = np.arange(200)[:, None]
    # Without jitter a delivered packet is exactly 3 samples old; anything else is a hold of the last one.
    fresh = got == k - 3
    held = ~fresh & (k >= 3)
    assert 0.2 < held[3:].mean() < 0.4
    prev = np.vstack([np.full((1, 200), -1.0), got[:-1]])
    np.testing.assert_array_equal(got[held], prev[held])


def test_jitter_delays_packets_by_at_most_jitter_max():
    ch = chan.make_channel(initial((300,)), 5, jitter_max_samples=6, rng=np.random.default_rng(3))
    got = run(ch, 400, (300,))
    age = np.arange(400)[:, None] - got
    assert age[50:].min() >= 5
    # Late packets make the receiver hold; bounded skipping lets it catch up again.
    assert age[50:].max() <= 5 + 6 + 8
    assert np.mean(age[50:]) < 5 + 6


@settings(max_examples=30, deadline=None)
@given(
    d0=st.integers(0, 30),
    d1=st.integers(0, 30),
    t_change=st.integers(0, 60),
    jitter=st.integers(0, 5),
    loss=st.sampled_from([0.0, 0.1, 0.5]),
    max_skip=st.integers(0, 3),
    seed=st.integers(0, 2**16),
)
def test_never_from_the_future_never_back_in_time(d0, d1, t_change, jitter, loss, max_skip, seed):
    """Property: the receiver's playback clock only advances to at most ``k - d(k)`` (nothing from the
    future), never goes back (it waits after a delay growth) and advances at most ``1 + max_skip`` per
    sample; what is delivered is never newer than the clock and never older than what was delivered
    before; without loss it lags the clock by at most the jitter."""
    rng = np.random.default_rng(seed) if (jitter or loss) else None
    ch = chan.make_channel(
        initial((3,)),
        d0,
        capacity_samples=30,
        jitter_max_samples=jitter,
        loss_prob=loss,
        max_skip=max_skip,
        rng=rng,
    )
    clocks = []
    got = run(ch, 120, (3,), changes={t_change: d1}, clocks=clocks)
    clock = np.array(clocks)
    k = np.arange(120)[:, None]
    d = np.where(k >= t_change, d1, d0)
    prev_clock = np.vstack([np.full((1, 3), -1 - d0), clock[:-1]])
    assert np.all((clock <= k - d) | (clock == prev_clock))
    assert np.all(np.diff(clock, axis=0) >= 0)
    assert np.all(np.diff(clock, axis=0) <= 1 + max_skip)
    assert np.all((got <= clock) | (got == -1))
    assert np.all(np.diff(got, axis=0) >= 0)
    if loss == 0:
        assert np.all((got >= clock - jitter) | (clock - jitter < 0))
