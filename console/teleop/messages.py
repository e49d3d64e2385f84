"""Message layout shared by every controller, and the local measurement record.

Both directions use one layout so that a controller switch, a delay change or a lost packet never leaves a
receiver with a message it cannot read: every slot except the wave and energy slots carries a physical
quantity that any controller can interpret. Shape of a message: ``(*batch, n_axes, MSG_LEN)``.

Slots (master -> slave | slave -> master):

- ``X`` position (m): ``x_m`` | ``x_s``
- ``V`` velocity (m/s): ``x_m'`` | ``x_s'``
- ``A`` acceleration (m/s^2) estimate: ``x_m''`` | ``x_s''``
- ``F_SENSE`` measured external force (N): hand force ``F_h`` (zero without a handle sensor) | environment
  force ``F_e``
- ``F_ACT`` actuator force the sender commanded this sample (N), in the sign convention of
  :mod:`console.teleop.controllers`: ``F_m`` (positive resists the operator) | ``F_s`` (positive pushes the
  slave forward)
- ``WAVE`` wave variable ``u_m`` | ``v_s`` (sqrt(N W)); meaningful only when ``TAG`` is the wave controller
- ``WAVE_E`` cumulative wave energy sent, ``sum w^2/2 dt`` (J)
- ``PORT_E`` cumulative energy that entered the teleoperator at the sender's port (J), for the passivity layer
- ``TAG`` registry index of the controller that wrote the message, ``NO_TAG`` for the channel's initial fill
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

X, V, A, F_SENSE, F_ACT, WAVE, WAVE_E, PORT_E, TAG = range(9)
MSG_LEN = 9
#: Tag of a message no controller wrote (the channel's initial fill): receivers treat it as "physical only".
NO_TAG = -1.0


class Local(NamedTuple):
    """Local measurements at one side, each ``(*batch, n_axes)``.

    ``f`` is the hand force at the master (zeros when the handle has no force sensor) and the environment
    force at the slave (positive pushes the slave back).
    """

    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    f: np.ndarray


#: Default of the optional slots: :func:`pack` recognises it by identity, which spares the common call the
#: type and value tests an explicit argument needs.
_UNSET = 0.0


def pack(
    local: Local,
    f_act: np.ndarray,
    tag: float,
    wave: np.ndarray | float = _UNSET,
    wave_e: np.ndarray | float = _UNSET,
    port_e: np.ndarray | float = _UNSET,
) -> np.ndarray:
    """Message ``(*batch, n_axes, MSG_LEN)`` from a side's measurements and its output."""
    x, v, a, f = local
    shape = x.shape
    try:
        fill = _FILLS[shape, tag]
    except (KeyError, TypeError):  # a new shape or writer, or a tag given as a 0-d array
        fill = _fill(shape, float(tag))
    zero, tags, axes, template = fill
    if (
        wave is _UNSET
        and wave_e is _UNSET
        and port_e is _UNSET
        and getattr(v, "shape", None) == getattr(a, "shape", None) == getattr(f, "shape", None) == shape
        and getattr(f_act, "shape", None) == shape
    ):
        # No slot to broadcast: copy the empty and tag slots in one block and write the five others.
        msg = template.copy()
        msg[0], msg[1], msg[2], msg[3], msg[4] = x, v, a, f, f_act
        return msg.transpose(axes)
    slots = [
        x,
        v,
        a,
        f,
        f_act,
        zero if isinstance(wave, float) and wave == 0.0 else wave,
        zero if isinstance(wave_e, float) and wave_e == 0.0 else wave_e,
        zero if isinstance(port_e, float) and port_e == 0.0 else port_e,
        tags,
    ]
    for i in (4, 5, 6, 7):  # the measurements already have the shape; outputs may broadcast
        s = slots[i]
        if getattr(s, "shape", None) != shape:
            slots[i] = np.broadcast_to(s, shape)
    # One C-level stack into slot-major memory, returned as a transposed view: several times faster than
    # filling the last axis slot by slot, and the shape callers see is the same.
    return np.array(slots, dtype=float).transpose(axes)


_FILLS: dict[tuple, tuple] = {}


def _fill(shape: tuple[int, ...], tag: float) -> tuple:
    """The empty slot, the tag slot, the slot-last axis order and a slot-major message holding only those
    two, for one message shape and writer."""
    if len(_FILLS) > 256:  # shapes come from a handful of batch sizes; never grow without bound
        _FILLS.clear()
    zero, tags = _const(shape, 0.0), _const(shape, tag)
    template = np.array((zero,) * (MSG_LEN - 1) + (tags,))
    fill = _FILLS[shape, tag] = (zero, tags, (*range(1, len(shape) + 1), 0), template)
    return fill


_CONSTS: dict[tuple, np.ndarray] = {}


def _const(shape: tuple[int, ...], value: float) -> np.ndarray:
    """A cached read-only array full of ``value`` (tags and empty slots are the same every sample)."""
    key = (shape, value)
    a = _CONSTS.get(key)
    if a is None:
        if len(_CONSTS) > 256:  # shapes come from a handful of batch sizes; never grow without bound
            _CONSTS.clear()
        a = np.full(shape, value)
        a.flags.writeable = False
        _CONSTS[key] = a
    return a


def initial_message(local: Local) -> np.ndarray:
    """What a receiver sees before the first packet arrives: the sender at rest where it starts, no force."""
    return pack(local, np.zeros_like(local.x), NO_TAG)


def zeros_local(shape: tuple[int, ...]) -> Local:
    """All-zero measurements of shape ``(*batch, n_axes)``."""
    z = np.zeros(shape)
    return Local(z, z.copy(), z.copy(), z.copy())
