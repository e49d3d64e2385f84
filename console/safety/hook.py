"""The layer as a drop-in callable for the 1-DOF teleoperation simulator.

The simulator calls ``safety(x_s, v_s, F_e, F_cmd, dt) -> F_applied`` right before the slave actuator, once
per teleoperation sample, with batched arrays. The layer runs locally at the slave, below whichever
controller is selected and without delay; the callable carries the approach/contact phase between calls.
``x_s`` is not used: like the report, the law works from the force and velocity the slave measures, not
from a distance to a surface it does not know.

Called once per sample, the layer can only tighten its boundary by the worst case over ``dt`` (exact bounds,
lower admissible approach speed); see :mod:`console.safety.hybrid` for running it at a higher local rate.
"""

from __future__ import annotations

import numpy as np

from console.safety.hybrid import SafetyParams, SafetyState, step


class OneDofFilter:
    """Stateful wrapper of :func:`console.safety.hybrid.step` with the simulator's hook signature."""

    def __init__(self, params: SafetyParams):
        self.params = params
        self.state: SafetyState | None = None
        #: Samples in which the layer changed the command, per batch element.
        self.intervention_samples: np.ndarray = np.zeros((), dtype=int)
        #: Whether it changed the command in the latest sample, per batch element (a numpy bool for one).
        self.last_intervened: np.ndarray | np.bool_ = np.zeros((), dtype=bool)

    def reset(self) -> None:
        self.state = None
        self.intervention_samples = np.zeros((), dtype=int)
        self.last_intervened = np.zeros((), dtype=bool)

    @property
    def in_contact(self) -> np.ndarray | np.bool_:
        return np.zeros((), dtype=bool) if self.state is None else self.state.in_contact

    def __call__(self, x_s, v_s, f_e, f_cmd, dt) -> np.ndarray:
        del x_s  # the law uses measured force and velocity only
        v, f, cmd = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (v_s, f_e, f_cmd)))
        if self.state is None or self.state.in_contact.shape != v.shape:
            self.state = SafetyState.initial(v.shape)
            self.intervention_samples = np.zeros(v.shape, dtype=int)
        force, self.state, intervened = step(self.params, self.state, v, f, cmd, float(dt))
        self.last_intervened = intervened
        self.intervention_samples = self.intervention_samples + intervened
        return force


def make_onedof_filter(params: SafetyParams | None = None) -> OneDofFilter:
    """A ``safety(x_s, v_s, F_e, F_cmd, dt) -> F_applied`` hook for ``console.sim.onedof``."""
    return OneDofFilter(SafetyParams() if params is None else params)
