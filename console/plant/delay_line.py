"""Integer-sample delay line with explicit state: ``y[k] = u[k - n]``.

The ring buffer is part of the state, so the delay is a pure function of its inputs and a batch of lines
(one per axis, per configuration of a sweep) advances in one call. A delay is a whole number of samples
(ARCHITECTURE.md: "Delay is an integer number of samples").
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class DelayLineState(NamedTuple):
    """Ring buffer of the last ``n`` inputs, shape ``(*batch, n)``; ``head`` indexes the oldest one."""

    buffer: np.ndarray
    head: int


def delay_init(
    batch_shape: tuple[int, ...], n_samples: int, fill: float | np.ndarray = 0.0
) -> DelayLineState:
    """A line of ``n_samples`` (>= 0) whose past inputs all equal ``fill`` (broadcast to ``batch_shape``)."""
    if n_samples < 0 or int(n_samples) != n_samples:
        raise ValueError(f"n_samples must be a non-negative integer, got {n_samples!r}")
    fill = np.broadcast_to(np.asarray(fill, dtype=float), tuple(batch_shape))
    buffer = np.repeat(fill[..., None], int(n_samples), axis=-1)
    return DelayLineState(buffer, 0)


def delay_samples(state: DelayLineState) -> int:
    """The delay of the line, in samples."""
    return state.buffer.shape[-1]


def delay_step(state: DelayLineState, u: np.ndarray) -> tuple[DelayLineState, np.ndarray]:
    """Push ``u`` (shape ``batch``) and return ``(new_state, u delayed by n samples)``."""
    u = np.asarray(u, dtype=float)
    n = state.buffer.shape[-1]
    if u.shape != state.buffer.shape[:-1]:
        raise ValueError(f"input shape {u.shape} != the line's batch shape {state.buffer.shape[:-1]}")
    if n == 0:
        return state, u.copy()
    y = state.buffer[..., state.head].copy()
    buffer = state.buffer.copy()
    buffer[..., state.head] = u
    return DelayLineState(buffer, (state.head + 1) % n), y
