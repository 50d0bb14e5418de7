"""The machine in time: hardware interfaces, the simulated machine, control and the loop.

- :mod:`.hardware`: the machine interface (lifecycle, boards, A/D, safety I/O).
- :mod:`.calibration`: encoder, load-cell and voltage calibrations.
- :mod:`.motor`: the DC motor model and the thesis's motor law.
- :mod:`.plant`, :mod:`.sim`: the MuJoCo plant and the simulated machine (the default),
  calibrated against the thesis's experiments (:mod:`.calibrate`; the ideal machine:
  ``PlantParams.ideal()``, ``SensorParams.ideal()``).
- :mod:`.control`: the controller interface and the thesis's PID.
- :mod:`.hybrid`, :mod:`.wrench_profile`: hybrid position/force control with the torque
  distribution in the loop, and desired-wrench profiles.
- :mod:`.homing`: homing the incremental encoders at power-up.
- :mod:`.trajectory`: the thesis test trajectory and waypoint profiles (speed scaling).
- :mod:`.feedforward`: the model's feed-forward torques of a trajectory, computed before
  the run.
- :mod:`.safety`: per-cycle safety checks (joint travel: :class:`rppm_opt.models.JointLimits`).
- :mod:`.loop`, :mod:`.log`: the control loop and the run log.
- :func:`simulate`: everything above in one call.
"""

from rppm_opt.models.limits import JointLimits
from rppm_opt.runtime.calibration import EncoderCalibration, LoadCellCalibration, VoltageSaturation
from rppm_opt.runtime.control import (
    Command,
    Controller,
    ControlState,
    Desired,
    PIDController,
    PIDGains,
)
from rppm_opt.runtime.feedforward import FeedforwardTable, ModelFeedforward, feedforward_table
from rppm_opt.runtime.hardware import Lifecycle, Machine, Reading, SafetyInputs
from rppm_opt.runtime.homing import HomingResult, home, power_up_machine
from rppm_opt.runtime.hybrid import FaultPolicy, HybridController, HybridGains
from rppm_opt.runtime.log import RunLog, summarize
from rppm_opt.runtime.loop import ControlLoop, Run
from rppm_opt.runtime.motor import DCMotor, MotorLaw
from rppm_opt.runtime.plant import Plant, PlantParams
from rppm_opt.runtime.safety import SafetyMonitor
from rppm_opt.runtime.sim import Faults, SensorParams, SimulatedMachine
from rppm_opt.runtime.simulate import THESIS_PID, register_controller, simulate
from rppm_opt.runtime.trajectory import (
    START_POSES,
    Hold,
    ThesisTrajectory,
    TimeScaled,
    Trajectory,
    WaypointTrajectory,
    start_pose,
)
from rppm_opt.runtime.wrench_profile import (
    ConstantWrench,
    RampWrench,
    StepWrench,
    WrenchProfile,
)

__all__ = [
    "START_POSES",
    "THESIS_PID",
    "Command",
    "ConstantWrench",
    "ControlLoop",
    "ControlState",
    "Controller",
    "DCMotor",
    "Desired",
    "EncoderCalibration",
    "FaultPolicy",
    "Faults",
    "FeedforwardTable",
    "Hold",
    "HomingResult",
    "HybridController",
    "HybridGains",
    "JointLimits",
    "Lifecycle",
    "LoadCellCalibration",
    "Machine",
    "ModelFeedforward",
    "MotorLaw",
    "PIDController",
    "PIDGains",
    "Plant",
    "PlantParams",
    "RampWrench",
    "Reading",
    "Run",
    "RunLog",
    "SafetyInputs",
    "SafetyMonitor",
    "SensorParams",
    "SimulatedMachine",
    "StepWrench",
    "ThesisTrajectory",
    "TimeScaled",
    "Trajectory",
    "VoltageSaturation",
    "WaypointTrajectory",
    "WrenchProfile",
    "feedforward_table",
    "home",
    "power_up_machine",
    "register_controller",
    "simulate",
    "start_pose",
    "summarize",
]
