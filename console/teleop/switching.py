"""Run-time controller switching without reset or force jump (bumpless transfer), one side at a time.

A switch does two things, at the same sample on both sides:

1. The new controller's state is built from what the side measures now, the last message it received and
   the force it output at the previous sample (``Controller.master_init`` / ``slave_init``): filters start
   at their equilibrium for the current force (the RSC compliance at ``F_e / Kc``), integrators are
   back-calculated so the new law continues the current force (the wave's slave command is set off the
   slave by what its PD needs to keep pushing), and the passivity layer's energy books start empty.
2. At the first sample after the switch the side records ``offset = F_previous - F_new`` and outputs
   ``F_new + offset``, so the force continues from where it was; the offset then fades as
   ``exp(-t / TRANSFER_TAU_S)``. Whatever the two laws disagree on (pd gives the master no force, kff
   gives it the contact force) reaches the operator as a smooth first-order ramp, never as a step.

Messages already in flight were written by the old controller; every controller reads only the physical
slots of such messages (see :mod:`console.teleop.messages`), so they stay meaningful across the switch.
Changing gains is a switch to the same controller with new gains: its state carries on and only the
output offset fades. Sign convention: see :mod:`console.teleop.controllers._base`.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from console.teleop.controllers import Controller
from console.teleop.gains import Gains
from console.teleop.messages import F_ACT, Local

#: Time constant of the fade from the old controller's force to the new one's (s): well below a reaching
#: movement (~0.5 s) so the new law takes over quickly, well above the 1 ms sample so no step is felt.
TRANSFER_TAU_S = 0.05


class SideRuntime(NamedTuple):
    """One side's running controller: law, gains, state and the fading transfer offset."""

    ctrl: Controller
    gains: Gains
    state: object
    offset: np.ndarray  # force added to the law's output, fading to zero (N)
    last_force: np.ndarray  # force output at the previous sample (N)
    rebase: bool  # set by a switch: the next step takes the offset from last_force


def start(ctrl: Controller, gains: Gains, local: Local, msg: np.ndarray, side: str) -> SideRuntime:
    """Side runtime at start-up: state from the measurements, no offset."""
    init = ctrl.master_init if side == "master" else ctrl.slave_init
    z = np.zeros_like(local.x)
    return SideRuntime(ctrl, gains, init(gains, local, msg), _no_offset(z), z.copy(), False)


#: Read-only zeros whose views stand for "no offset": a runtime that has never switched skips the fade.
_ZEROS = np.zeros(64)
_ZEROS.flags.writeable = False


def _no_offset(z: np.ndarray) -> np.ndarray:
    """``z`` (zeros like the measurements) as a view of :data:`_ZEROS` when it is a small float64 array."""
    if type(z) is not np.ndarray or z.dtype != _ZEROS.dtype or z.size > _ZEROS.size:
        return z
    return _ZEROS[: z.size].reshape(z.shape)


def switch(
    rt: SideRuntime, ctrl: Controller, gains: Gains, local: Local, msg: np.ndarray, side: str
) -> SideRuntime:
    """Hand over to ``ctrl`` with ``gains`` from the next step on (see the module docstring)."""
    if ctrl.name == rt.ctrl.name:
        # A gain change: the law's state (filters, integrators, energy books) carries on.
        state = rt.state
    else:
        init = ctrl.master_init if side == "master" else ctrl.slave_init
        state = init(gains, local, msg, rt.last_force)
    return SideRuntime(ctrl, gains, state, rt.offset, rt.last_force, True)


def _step(rt: SideRuntime, fn, local: Local, msg: np.ndarray, dt: float, tau_s: float):
    ctrl, gains, state, offset, last_force, rebase = rt
    f_new, out, state = fn(gains, state, local, msg, dt)
    if rebase:
        offset = last_force - f_new
    force = f_new + offset
    out[..., F_ACT] = force
    # Zero fades to itself; tuple.__new__ skips the generated __new__'s argument handling.
    fade = offset if offset.base is _ZEROS else offset * _decay(dt, tau_s)
    return force, out, _new(SideRuntime, (ctrl, gains, state, fade, force, False))


_new = tuple.__new__


@functools.lru_cache(maxsize=16)
def _decay(dt: float, tau_s: float) -> float:
    """The offset's fade over one sample (the same few (dt, tau) pairs every sample)."""
    return math.exp(-dt / tau_s)


def master_step(rt: SideRuntime, local: Local, msg: np.ndarray, dt: float, tau_s: float = TRANSFER_TAU_S):
    """``(F_m, msg_to_slave, runtime)`` for one sample."""
    return _step(rt, rt.ctrl.master_step, local, msg, dt, tau_s)


def slave_step(rt: SideRuntime, local: Local, msg: np.ndarray, dt: float, tau_s: float = TRANSFER_TAU_S):
    """``(F_s, msg_to_master, runtime)`` for one sample."""
    return _step(rt, rt.ctrl.slave_step, local, msg, dt, tau_s)
