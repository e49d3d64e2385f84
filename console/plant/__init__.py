"""Plant models of the workstation: pure math, explicit state, time as an argument.

Every model is a frozen parameter dataclass, a NamedTuple state and a pure
``step(params, state, inputs, dt_s) -> (new_state, output)``, vectorized over leading batch axes. The
modules (each with its own ``init`` and ``step``) are the public surface, with their main types below:

* :mod:`~console.plant.master` - the 6-joint master, ``J^T F`` torque helper;
* :mod:`~console.plant.leadscrew` - gross-stage lead screws and tool roll with backlash;
* :mod:`~console.plant.hydraulics` - hydraulic wrist and gripper: delay of eq. (4.1) and RC lag;
* :mod:`~console.plant.delay_line` - integer-sample delay line;
* :mod:`~console.plant.pid` - joint PID with anti-windup and dead-band (section 4.2);
* :mod:`~console.plant.sensors` - Hall-effect sensors and their compensation, encoders;
* :mod:`~console.plant.tissue` - eq. (6.4) contact on planes, patches and meshes;
* :mod:`~console.plant.operator` - hand impedance and intended trajectories.
"""

from console.plant import delay_line, hydraulics, leadscrew, master, operator, pid, sensors, tissue
from console.plant._integrate import mass_damper_zoh
from console.plant.delay_line import DelayLineState
from console.plant.hydraulics import HydraulicOutput, HydraulicParams, HydraulicState, TubeSection
from console.plant.leadscrew import LeadScrewInputs, LeadScrewOutput, LeadScrewParams, LeadScrewState
from console.plant.master import (
    ArmGravity,
    JointTorques,
    MasterInputs,
    MasterOutput,
    MasterParams,
    MasterState,
    wrench_to_joint_torque,
)
from console.plant.operator import CoupledInputs, CoupledOutput, CoupledState, OperatorParams, Trajectory
from console.plant.pid import PIDOutput, PIDParams, PIDState
from console.plant.sensors import HallCharacteristic, HallSensorParams
from console.plant.tissue import (
    BumpPatch,
    Contact,
    FreeSpace,
    MeshSurface,
    ParaboloidPatch,
    Plane,
    SignedDistance,
    TissueParams,
    contact,
)

__all__ = [
    "ArmGravity",
    "BumpPatch",
    "Contact",
    "CoupledInputs",
    "CoupledOutput",
    "CoupledState",
    "DelayLineState",
    "FreeSpace",
    "HallCharacteristic",
    "HallSensorParams",
    "HydraulicOutput",
    "HydraulicParams",
    "HydraulicState",
    "JointTorques",
    "LeadScrewInputs",
    "LeadScrewOutput",
    "LeadScrewParams",
    "LeadScrewState",
    "MasterInputs",
    "MasterOutput",
    "MasterParams",
    "MasterState",
    "MeshSurface",
    "OperatorParams",
    "PIDOutput",
    "PIDParams",
    "PIDState",
    "ParaboloidPatch",
    "Plane",
    "SignedDistance",
    "TissueParams",
    "Trajectory",
    "TubeSection",
    "contact",
    "delay_line",
    "hydraulics",
    "leadscrew",
    "mass_damper_zoh",
    "master",
    "operator",
    "pid",
    "sensors",
    "tissue",
    "wrench_to_joint_torque",
]
