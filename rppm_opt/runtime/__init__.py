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

from rppm_opt.models.drives import DCMotor, MotorLaw
from rppm_opt.models.joint_limits import JointLimits
from rppm_opt.planning.feedforward import FeedforwardTable, ModelFeedforward, feedforward_table
from rppm_opt.planning.trajectory import (
    START_POSES,
    Hold,
    ThesisTrajectory,
    TimeScaled,
    Trajectory,
    WaypointTrajectory,
    start_pose,
)
from rppm_opt.runtime.control.base import Command, Controller, ControlState, Desired
from rppm_opt.runtime.control.hybrid import FaultPolicy, HybridController, HybridGains
from rppm_opt.runtime.control.pid import PIDController, PIDGains
from rppm_opt.runtime.control.wrench_profile import (
    ConstantWrench,
    RampWrench,
    StepWrench,
    WrenchProfile,
)
from rppm_opt.runtime.homing import HomingResult, home, power_up_machine
from rppm_opt.runtime.log import RunLog, summarize
from rppm_opt.runtime.loop import ControlLoop, Run
from rppm_opt.runtime.machines.base import Lifecycle, Machine, Reading, SafetyInputs
from rppm_opt.runtime.machines.scaling import (
    EncoderCalibration,
    LoadCellCalibration,
    VoltageSaturation,
)
from rppm_opt.runtime.machines.sim.machine import Faults, SensorParams, SimulatedMachine
from rppm_opt.runtime.machines.sim.plant import Plant, PlantParams
from rppm_opt.runtime.run import register_controller, simulate
from rppm_opt.runtime.safety import SafetyMonitor

__all__ = [
    "START_POSES",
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
