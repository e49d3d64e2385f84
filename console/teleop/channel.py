"""Delayed communication channel, one per direction.

A ring buffer of fixed-length message vectors stamped with the sample index at which they were sent. Delay is
an integer number of samples (one sample = one control period, 1 ms at 1 kHz), chosen per batch item.
Optional per-packet jitter (uniform in ``0..jitter_max`` extra samples) and packet loss come from an explicit
``numpy.random.Generator``, so a seeded run is reproducible.

What the receiver sees, at sample ``k`` with current delay ``d``:

- A packet sent at sample ``s`` has arrived when ``s + d + jitter(s) <= k`` and it was not lost.
- A *playback clock* ``p`` bounds which packets may be delivered. It never goes back and it advances by at
  most ``1 + max_skip`` per sample: ``p(k) = max(p(k-1), min(p(k-1) + 1 + max_skip, k - d))``.
- The delivered message is the newest arrived packet with ``last < s <= p``; if there is none (a loss, a
  late packet, or the delay just grew) the receiver holds the last delivered message.

Consequences, which the tests check: a packet is delivered only once it is at least ``d`` old (nothing from
the future) and the delivered stamp never decreases. When the delay grows by ``D`` samples the receiver
repeats the last message for ``D`` samples and then resumes at normal rate; when it shrinks by ``D`` it plays
back ``1 + max_skip`` packets per sample (skipping ``max_skip``) until the new delay is reached, so the
received signal speeds up but does not jump (a lost or late packet is skipped over, as it must be, once a
newer one is there). Before the first packet arrives the receiver sees the initial message given at
creation.

The arrival test uses the delay in force when the packet is read, so a delay change also applies to packets
in flight. The buffer arrays are updated in place (a functional copy of a 2 s buffer per sample would cost
far more than the rest of the loop) and the delivered message may be a view into the buffer, so receivers
must not write to it; everything else about the channel is explicit in :class:`Channel`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Largest delay the console accepts at its edges, in milliseconds (2 s covers transcontinental links).
MAX_DELAY_MS = 2000
#: Largest delay jitter the console accepts at its edges, in milliseconds.
MAX_JITTER_MS = 200
#: Extra slots searched below the playback clock for the newest arrived packet: a run of lost packets
#: longer than this makes the receiver hold until a newer packet arrives, instead of scanning further back.
LOSS_SCAN_SAMPLES = 8


def delay_samples_from_ms(delay_ms, dt_s: float) -> np.ndarray:
    """Convert an edge value in ms to an integer number of samples (rounded), checking 0..MAX_DELAY_MS."""
    d = np.asarray(delay_ms, dtype=float)
    if np.any(d < 0) or np.any(d > MAX_DELAY_MS) or not np.all(np.isfinite(d)):
        raise ValueError(f"delay_ms must be within [0, {MAX_DELAY_MS}], got {delay_ms!r}")
    return np.rint(d * 1e-3 / dt_s).astype(np.int64)


@dataclass
class Channel:
    """State of one direction. Create with :func:`make_channel`; use :func:`step` once per sample.

    Two buffer layouts, switched as the mode changes: in integer mode (one delay, one clock for the whole
    batch, packets on time) ``buf`` is slot-major ``(L, MSG_LEN, B, n_axes)``, so a send and a delivery are
    contiguous copies; in array mode it is item-major ``(L, B, MSG_LEN, n_axes)``, so fetching each item's
    own slot reads one contiguous row per item.
    """

    buf: np.ndarray  # messages by slot s % L, layout by mode (see above)
    jitter: np.ndarray  # (L, B) int extra samples of each slot's packet
    lost: np.ndarray  # (L, B) bool
    delay: np.ndarray  # (B,) int samples
    clock_array: np.ndarray  # (B,) int playback clock p (array mode)
    last_array: np.ndarray  # (B,) int stamp of the delivered message (array mode)
    out: np.ndarray  # (MSG_LEN, B, n_axes) delivered message (possibly a view)
    batch_shape: tuple[int, ...]
    jitter_max: int
    loss_prob: float
    max_skip: int
    rng: np.random.Generator | None
    k: int = 0  # next sample index to send
    # Integer mode: the clock is a Python int and the delivered packet one slot (the 1 kHz loop's case).
    scalar: bool = False
    clock_int: int = 0
    last_int: int = -1
    uniform_delay: bool = True
    item_rows: np.ndarray = field(default=None, repr=False)  # arange(B), cached for gathers
    clock_slot: np.ndarray = field(default=None, repr=False)  # clock_array % L (array mode, on-time packets)
    # Integer mode's views, rebuilt when the buffer or the sender's array changes: the last message sent
    # and its slot-major view, and every buffer slot seen as a message.
    sent: np.ndarray = field(default=None, repr=False)
    sent_shape: tuple = field(default=None, repr=False)
    sent_sm: np.ndarray = field(default=None, repr=False)
    slots_of: np.ndarray = field(default=None, repr=False)
    slots: np.ndarray = field(default=None, repr=False)

    @property
    def capacity(self) -> int:
        """Largest delay plus jitter the buffer can hold, in samples."""
        return self.buf.shape[0] - 1 - self.max_skip - LOSS_SCAN_SAMPLES

    @property
    def clock(self) -> np.ndarray:
        """Receiver playback clock per batch item (flat)."""
        return np.full_like(self.clock_array, self.clock_int) if self.scalar else self.clock_array

    @property
    def last(self) -> np.ndarray:
        """Send stamp of the delivered message per batch item (flat)."""
        return np.full_like(self.last_array, self.last_int) if self.scalar else self.last_array


def make_channel(
    initial: np.ndarray,
    delay_samples,
    *,
    capacity_samples: int | None = None,
    jitter_max_samples: int = 0,
    loss_prob: float = 0.0,
    max_skip: int = 1,
    rng: np.random.Generator | None = None,
) -> Channel:
    """Channel preloaded with ``initial`` (``(*batch, n_axes, MSG_LEN)``), delay per batch item.

    ``capacity_samples`` is the largest delay (without jitter) the channel must support later; it defaults
    to the initial delay. Jitter or loss need ``rng``.
    """
    initial = np.asarray(initial, dtype=float)
    batch_shape = initial.shape[:-2]
    B = int(np.prod(batch_shape, dtype=np.int64))
    n_axes, msg_len = initial.shape[-2:]
    flat = np.ascontiguousarray(np.moveaxis(initial.reshape(B, n_axes, msg_len), -1, 0))  # (MSG_LEN, B, n)
    delay = np.broadcast_to(np.asarray(delay_samples, dtype=np.int64), batch_shape).reshape(B).copy()
    if np.any(delay < 0):
        raise ValueError("delay_samples must be >= 0")
    if not 0.0 <= loss_prob < 1.0:
        raise ValueError(f"loss_prob must be in [0, 1), got {loss_prob}")
    if jitter_max_samples < 0 or max_skip < 0:
        raise ValueError("jitter_max_samples and max_skip must be >= 0")
    if (jitter_max_samples > 0 or loss_prob > 0) and rng is None:
        raise ValueError("jitter or packet loss needs an explicit numpy Generator (rng=)")
    cap = int(delay.max(initial=0) if capacity_samples is None else capacity_samples)
    if cap < delay.max(initial=0):
        raise ValueError(f"capacity_samples {cap} below the initial delay {delay.max()}")
    L = cap + jitter_max_samples + 1 + max_skip + LOSS_SCAN_SAMPLES
    ch = Channel(
        buf=np.ascontiguousarray(np.broadcast_to(flat.transpose(1, 0, 2), (L, B, msg_len, n_axes))),
        jitter=np.zeros((L, B), dtype=np.int64),
        lost=np.zeros((L, B), dtype=bool),
        delay=delay,
        clock_array=-1 - delay,
        last_array=np.full(B, -1, dtype=np.int64),
        out=flat.copy(),  # not a buffer slot: the first sends overwrite those
        batch_shape=batch_shape,
        jitter_max=int(jitter_max_samples),
        loss_prob=float(loss_prob),
        max_skip=int(max_skip),
        rng=rng,
        uniform_delay=bool(B == 0 or delay.min() == delay.max()),
        item_rows=np.arange(B),
        clock_slot=(-1 - delay) % L,
    )
    _try_scalar(ch)
    return ch


def _try_scalar(ch: Channel) -> None:
    """Enter integer mode when the whole batch shares delay, clock and stamp and packets are on time."""
    if ch.scalar or ch.jitter_max or ch.loss_prob or ch.delay.size == 0 or not ch.uniform_delay:
        return
    c, l = ch.clock_array, ch.last_array
    if c.min() == c.max() and l.min() == l.max():
        ch.scalar, ch.clock_int, ch.last_int = True, int(c[0]), int(l[0])
        ch.buf = np.ascontiguousarray(ch.buf.transpose(0, 2, 1, 3))  # to slot-major


def _leave_scalar(ch: Channel) -> None:
    ch.clock_array[:], ch.last_array[:], ch.scalar = ch.clock_int, ch.last_int, False
    ch.clock_slot = ch.clock_array % ch.buf.shape[0]
    ch.buf = np.ascontiguousarray(ch.buf.transpose(0, 2, 1, 3))  # to item-major
    ch.out = ch.out.copy()  # it was a slot of the old buffer


def set_delay(ch: Channel, delay_samples) -> None:
    """Change the delay (per batch item) from the next sample on; see the module docstring for the effect."""
    d = np.broadcast_to(np.asarray(delay_samples, dtype=np.int64), ch.batch_shape).reshape(-1)
    if np.any(d < 0) or np.any(d > ch.capacity - ch.jitter_max):
        raise ValueError(f"delay must be within [0, {ch.capacity - ch.jitter_max}] samples for this channel")
    ch.uniform_delay = bool(d.min() == d.max())
    if ch.scalar and not ch.uniform_delay:
        _leave_scalar(ch)
    ch.delay[:] = d
    _try_scalar(ch)


def step(ch: Channel, msg: np.ndarray) -> np.ndarray:
    """Send ``msg`` stamped with the current sample, then return what the receiver sees at this sample.

    With delay 0 the receiver gets ``msg`` itself. The result ``(*batch, n_axes, MSG_LEN)`` may be a view
    into the buffer: do not write to it; it stays valid while it is the delivered message and for at least
    ``max_skip + LOSS_SCAN_SAMPLES`` samples after; copy it to keep it longer.
    """
    k = ch.k
    buf = ch.buf
    L = buf.shape[0]
    slot = k % L
    if ch.scalar:
        # A sender that fills one array in place every sample (the workstation's packet) gets its view reused.
        sm = ch.sent_sm if msg is ch.sent and msg.shape == ch.sent_shape else _slot_major(ch, msg)
        ch.k = k + 1
        buf[slot] = sm
        c = ch.clock_int
        c = max(c, min(c + 1 + ch.max_skip, k - int(ch.delay[0])))
        ch.clock_int = c
        if c > ch.last_int:
            ch.last_int = c
            s = c % L
            ch.out = buf[s]
            if ch.slots_of is not buf:
                _slot_messages(ch)
            return ch.slots[s]
        return _as_message(ch)
    nd = msg.ndim
    M, n = msg.shape[-1], msg.shape[-2]
    sm = msg.transpose((nd - 1, *range(nd - 1))).reshape(M, -1, n)  # slot-major view of what pack built
    ch.k = k + 1
    buf[slot] = sm.transpose(1, 0, 2)
    B = buf.shape[1]
    if ch.rng is not None:
        if ch.jitter_max:
            ch.jitter[slot] = ch.rng.integers(0, ch.jitter_max + 1, size=B)
        if ch.loss_prob:
            ch.lost[slot] = ch.rng.random(B) < ch.loss_prob
    clock = np.maximum(ch.clock_array, np.minimum(ch.clock_array + (1 + ch.max_skip), k - ch.delay))
    if ch.jitter_max == 0 and ch.loss_prob == 0.0:
        # Every packet up to the clock has arrived: deliver the clock's own packet. Its slot follows the
        # clock by increments (an integer modulo per item costs more than the rest of this branch).
        slot_of = ch.clock_slot + (clock - ch.clock_array)
        slot_of -= L * (slot_of >= L)
        ch.clock_slot = slot_of
        stamp = clock
    else:
        stamp = _newest_arrived(ch, clock, k)
        slot_of = stamp % L
    ch.clock_array = clock
    fresh = stamp > ch.last_array
    all_fresh = fresh.all()
    if not all_fresh:
        stamp = np.where(fresh, stamp, ch.last_array)
    ch.last_array = stamp
    # Held items fetch a stale row here and get their kept message back just below.
    rows = np.take(buf.reshape(L * B, M, n), slot_of * B + ch.item_rows, axis=0)  # (B, MSG_LEN, n)
    if not all_fresh:
        # A held item keeps its earlier message, which may since have been overwritten in the buffer.
        rows[~fresh] = ch.out.transpose(1, 0, 2)[~fresh]
    ch.out = rows.transpose(1, 0, 2)
    if ch.uniform_delay:
        _try_scalar(ch)
    return _as_message(ch)


def _slot_major(ch: Channel, msg: np.ndarray) -> np.ndarray:
    """``msg`` as ``(MSG_LEN, B, n_axes)``: a view of what pack built or of a C-ordered packet (kept for
    the next sample), else a copy."""
    nd = msg.ndim
    M, n = msg.shape[-1], msg.shape[-2]
    sm = msg.transpose((nd - 1, *range(nd - 1))).reshape(M, -1, n)
    if np.may_share_memory(sm, msg):  # a copy would not follow the sender's later writes
        ch.sent, ch.sent_shape, ch.sent_sm = msg, msg.shape, sm
    return sm


def _slot_messages(ch: Channel) -> None:
    """Every slot of the integer-mode buffer as a message ``(L, *batch, n_axes, MSG_LEN)``, one view."""
    L, M, _, n = ch.buf.shape
    ch.slots = np.reshape(ch.buf.transpose(0, 2, 3, 1), (L, *ch.batch_shape, n, M), copy=False)
    ch.slots_of = ch.buf


def _as_message(ch: Channel) -> np.ndarray:
    """The delivered message as ``(*batch, n_axes, MSG_LEN)``, a view of :attr:`Channel.out`."""
    M, _, n = ch.out.shape
    return ch.out.transpose(1, 2, 0).reshape(*ch.batch_shape, n, M)


def _newest_arrived(ch: Channel, clock: np.ndarray, k: int) -> np.ndarray:
    """Largest stamp ``s <= clock`` among the last slots that has arrived, else -inf-like (hold)."""
    L = ch.buf.shape[0]
    window = ch.jitter_max + 1 + LOSS_SCAN_SAMPLES
    s = clock[None, :] - np.arange(window)[:, None]  # (window, B), newest first
    idx = s % L
    cols = ch.item_rows[None, :]
    arrived = (s + ch.delay[None, :] + ch.jitter[idx, cols] <= k) & ~ch.lost[idx, cols]
    # Stamps before the first send are the initial fill: always there.
    arrived |= s < 0
    first = np.argmax(arrived, axis=0)
    found = arrived[first, ch.item_rows]
    return np.where(found, s[first, ch.item_rows], np.iinfo(np.int64).min)


def delivered_stamp(ch: Channel) -> np.ndarray:
    """Send sample of the message currently delivered (``(*batch,)``; negative for the initial fill)."""
    return ch.last.reshape(ch.batch_shape)
