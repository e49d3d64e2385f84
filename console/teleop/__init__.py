"""Teleoperation under delay: channel, mapping, controllers, two-port analysis and task metrics.

Pure math: no I/O, no threads, no clocks; time and ``dt`` are arguments and every array carries a leading
batch shape and an axis dimension, ``(*batch, n_axes)``. Modules:

- :mod:`~console.teleop.channel` delayed channel per direction (delay, jitter, loss, delay changes)
- :mod:`~console.teleop.messages` the message layout both directions share
- :mod:`~console.teleop.mapping` registration, motion/force scaling, clutch
- :mod:`~console.teleop.controllers` the report's controllers, their gain schemas, the registry and the
  time-domain passivity layer
- :mod:`~console.teleop.switching` bumpless controller and gain changes at run time
- :mod:`~console.teleop.twoport` h-parameters, loop gain (eq. 5.9), Llewellyn, transparency, delay margin
- :mod:`~console.teleop.virtual_wall` passivity and stability bounds of a sampled wall
- :mod:`~console.teleop.metrics` task metrics (report 5.2.2)
"""

from console.teleop.controllers import CONTROLLERS, Controller, get_controller, validate_gains, with_tdpa
from console.teleop.gains import GainSpec
from console.teleop.messages import MSG_LEN, Local

__all__ = [
    "CONTROLLERS",
    "MSG_LEN",
    "Controller",
    "GainSpec",
    "Local",
    "get_controller",
    "validate_gains",
    "with_tdpa",
]
