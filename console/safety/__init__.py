"""Safety: the hybrid force-bounding law of report chapter 6 and the supervisor of report 4.3.

Pure math, no I/O and no clocks: time and the sample period are arguments. The force-bounding layer runs
locally at the slave below whichever teleoperation controller is selected; the monitor watches the whole
system independently of the controllers and turns every intervention into an event.
"""

from console.safety.boundary import (
    approach_speed_m_s,
    least_force_n,
    lower_margin_n,
    lower_speed_m_s,
    peak_force_n,
    safe_set_boundary,
    state_point,
    upper_margin_n,
    upper_speed_m_s,
)
from console.safety.events import Event, EventLog, force_bound_event
from console.safety.hook import OneDofFilter, make_onedof_filter
from console.safety.hybrid import SafetyParams, SafetyState, admissible_force_range, step, switching_law
from console.safety.monitor import (
    Command,
    Measured,
    MonitorLimits,
    MonitorOutput,
    MonitorState,
    measured_faults,
    monitor_step,
)
from console.safety.multidof import (
    available_joint_torque,
    filter_cartesian,
    normal_coordinates,
    normal_force_capability_n,
    normal_force_direction,
    normal_mass_kg,
    two_dof_cartesian_inertia,
)

__all__ = [
    "Command",
    "Event",
    "EventLog",
    "Measured",
    "MonitorLimits",
    "MonitorOutput",
    "MonitorState",
    "OneDofFilter",
    "SafetyParams",
    "SafetyState",
    "admissible_force_range",
    "approach_speed_m_s",
    "available_joint_torque",
    "filter_cartesian",
    "force_bound_event",
    "least_force_n",
    "lower_margin_n",
    "lower_speed_m_s",
    "make_onedof_filter",
    "measured_faults",
    "monitor_step",
    "normal_coordinates",
    "normal_force_capability_n",
    "normal_force_direction",
    "normal_mass_kg",
    "peak_force_n",
    "safe_set_boundary",
    "state_point",
    "step",
    "switching_law",
    "two_dof_cartesian_inertia",
    "upper_margin_n",
    "upper_speed_m_s",
]
