"""The controller interface shared by every teleoperation law.

Sign convention (every controller module follows it):

- ``x_m``, ``x_s`` point the same way: the slave tracks ``x_s -> x_m`` (the report's figure 5.1 reverses the
  slave axis; the two-port model restores that with ``i_out = -x_s'``, see :mod:`console.teleop.twoport`).
- ``F_m`` is the force the master actuator applies *against* the operator:
  ``M_m x_m'' + B_m x_m' = F_h - F_m``. Power into the teleoperator at the master port is ``F_m x_m'``.
- ``F_s`` pushes the slave forward: ``M_s x_s'' + B_s x_s' = F_s - F_e``; ``F_e`` (measured by the slave's
  force sensor) pushes it back. Power out of the teleoperator at the slave port is ``F_s x_s'``.

A controller is a master-side part and a slave-side part that only talk through the channel:

    master_step(gains, mstate, local_master, msg_from_slave, dt) -> (F_m, msg_to_slave, mstate)
    slave_step(gains, sstate, local_slave, msg_from_master, dt) -> (F_s, msg_to_master, sstate)

Everything is ``(*batch, n_axes)``; messages are ``(*batch, n_axes, MSG_LEN)`` in the layout of
:mod:`console.teleop.messages`. States are immutable tuples of arrays. ``master_init`` / ``slave_init``
build a state from the current measurements, the last received message and the force this side output at
the previous sample (``f_prev``, zeros at start-up): integrators are back-calculated so that the new law
continues that force, which is how a controller is started or switched in without a reset (see
:mod:`console.teleop.switching`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from console.teleop.gains import Gains, GainSpec
from console.teleop.messages import TAG, Local, V, X

State = Any
StepFn = Callable[[Gains, State, Local, np.ndarray, float], tuple[np.ndarray, np.ndarray, State]]
InitFn = Callable[..., State]  # (gains, local, msg, f_prev=None) -> state

#: Registry order; a message's TAG slot holds the index of its writer in this tuple.
NAMES = ("pd", "peff", "kff", "rsc", "kff_rsc", "wave", "four_channel", "four_channel_practical")


def tag_of(name: str) -> float:
    return float(NAMES.index(name))


@dataclass(frozen=True)
class Controller:
    """One teleoperation law. ``linear_model`` (None for nonlinear layers) feeds the two-port analysis."""

    name: str
    gains: tuple[GainSpec, ...]
    master_init: InitFn
    slave_init: InitFn
    master_step: StepFn
    slave_step: StepFn
    linear_model: Callable | None
    summary: str
    # Measurements beyond positions, velocities and the environment force that the law reads (locally or
    # from the other side's message): a loop without a handle sensor or acceleration estimate may skip them.
    needs_hand_force: bool = False
    needs_acceleration: bool = False

    @property
    def tag(self) -> float:
        return tag_of(self.name.split("+")[0])

    @property
    def gains_schema(self) -> tuple[GainSpec, ...]:
        """The declared gains (name, unit, range, default): the name the GUI and the REST API use."""
        return self.gains


def no_state(gains: Gains, local: Local, msg: np.ndarray, f_prev: np.ndarray | None = None) -> tuple:
    """Init for a memoryless side."""
    return ()


# Gain specs reused by several laws. Ranges bound what the 1 kHz loop can render without the force layer
# saturating: kp 2e5 N/m would already need a 5 N/mm actuator.
KP = GainSpec("kp_n_per_m", "N/m", 0.0, 2e5, 2000.0, "position gain of the slave's PD tracking loop")
KD = GainSpec("kd_n_s_per_m", "N s/m", 0.0, 2e3, 60.0, "velocity gain of the slave's PD tracking loop")
KF = GainSpec("kf", "1", 0.0, 10.0, 1.0, "force feedback gain: master force per unit feedback signal")
KC = GainSpec("kc_n_per_m", "N/m", 1.0, 1e6, 1000.0, "remote-site compliance stiffness")
BC = GainSpec("bc_n_s_per_m", "N s/m", 0.1, 1e4, 20.0, "remote-site compliance damping")


def slave_pd(gains: Gains, local: Local, msg: np.ndarray, x_off=None, v_off=None) -> np.ndarray:
    """Slave PD on the delayed master: ``Kp (x_m(t-T) - x_off - x_s) + Kd (x_m'(t-T) - v_off - x_s')``."""
    e_x, e_v = msg[..., X] - local.x, msg[..., V] - local.v
    if x_off is not None:
        e_x, e_v = e_x - x_off, e_v - v_off
    return gains["kp_n_per_m"] * e_x + gains["kd_n_s_per_m"] * e_v


_F64 = np.dtype(np.float64)


def float_axes(msg: np.ndarray, *arrays: np.ndarray) -> bool:
    """Whether ``msg`` is one unbatched float64 message ``(n_axes, MSG_LEN)`` and each of ``arrays`` a float64
    ``(n_axes,)`` vector: the case a law may step axis by axis in Python floats with the same results."""
    shape = msg.shape
    if len(shape) != 2 or msg.dtype != _F64:
        return False
    n = shape[:1]
    for a in arrays:
        if a.shape != n or a.dtype != _F64:
            return False
    return True


def msg_tag(msg: np.ndarray) -> np.ndarray:
    return msg[..., TAG]
