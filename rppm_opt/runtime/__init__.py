"""The machine in time: machines, controllers, the fused cycle, the loop and its log.

Subpackages:

- :mod:`.machines`: the one :class:`~rppm_opt.runtime.machines.base.Machine` interface the
  loop talks to (lifecycle, read, write, stop) and its implementations as peers: the board
  machine, the simulated machine on its MuJoCo plant (:mod:`rppm_opt.runtime.machines.sim`,
  calibrated against the thesis's experiments; the ideal machine:
  ``PlantParams.ideal()``, ``SensorParams.ideal()``), CiA 402 drives over CANopen with
  virtual nodes (:mod:`rppm_opt.runtime.machines.canopen`), a machine that replays a logged
  run's readings (:mod:`rppm_opt.runtime.machines.replay`), and the scalings between raw
  signals and physical units (:mod:`rppm_opt.runtime.machines.scaling`).
- :mod:`.control`: the controller interface and one module per law: the thesis's PID,
  its hybrid position/force law with the torque distribution in the loop, desired-wrench
  profiles.
- :mod:`.cycle`: the cycle's mathematics as one CasADi function built from the
  controller's symbolic law, its executor, the generated C and its harness.

Modules:

- :mod:`.run`: :func:`~rppm_opt.runtime.run.simulate`, everything in one call, and the
  factories of machines, controllers and trajectories by name.
- :mod:`.loop`: the control loop, one fixed period: read, FDS, IDS, controller, write, log.
- :mod:`.clock`: wall-clock pacing of the loop on hardware.
- :mod:`.safety`: the per-cycle safety checks.
- :mod:`.log`: the run log, pre-allocated, streamed to disk, written at the stop.
- :mod:`.homing`: homing the incremental encoders at power-up.

For convenience this package also re-exports the drive model
(:class:`~rppm_opt.models.drives.DCMotor`, :class:`~rppm_opt.models.drives.MotorLaw`), the
joint limits (:class:`~rppm_opt.models.joint_limits.JointLimits`), the trajectories
(:mod:`rppm_opt.planning.trajectory`) and the feed-forward table
(:mod:`rppm_opt.planning.feedforward`) that a run takes. The simulated machine's names
(``SimulatedMachine``, ``PlantParams``, ...) are imported on first use, so that the package
imports without MuJoCo.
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
from rppm_opt.runtime.machines.replay import ReplayMachine
from rppm_opt.runtime.machines.scaling import (
    EncoderCalibration,
    LoadCellCalibration,
    VoltageSaturation,
)
from rppm_opt.runtime.run import make_machine, register_controller, run_on_bus, simulate
from rppm_opt.runtime.safety import SafetyMonitor

#: The simulated machine's names, imported on first use: they need MuJoCo (the rest of
#: the runtime, the replay machine included, does not).
_SIMULATOR = {
    "Faults": "rppm_opt.runtime.machines.sim.machine",
    "SensorParams": "rppm_opt.runtime.machines.sim.machine",
    "SimulatedMachine": "rppm_opt.runtime.machines.sim.machine",
    "Plant": "rppm_opt.runtime.machines.sim.plant",
    "PlantParams": "rppm_opt.runtime.machines.sim.plant",
}


def __getattr__(name: str):
    if name not in _SIMULATOR:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(_SIMULATOR[name]), name)
    globals()[name] = value
    return value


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
    "ReplayMachine",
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
    "make_machine",
    "power_up_machine",
    "register_controller",
    "run_on_bus",
    "simulate",
    "start_pose",
    "summarize",
]
