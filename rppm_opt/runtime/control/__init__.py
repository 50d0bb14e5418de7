"""Controllers: one file per control law on one base (:mod:`.base`).

- :mod:`.base`: :class:`~rppm_opt.runtime.control.base.Controller`, what the loop calls every
  cycle, and the symbolic interface the fused cycle asks a law for.
- :mod:`.pid`: the thesis's joint-space PID through the motor law.
- :mod:`.hybrid`: the thesis's hybrid position/force law with the torque distribution in the
  loop.
- :mod:`.ctc`: computed-torque control in task space, optionally with an internal preload
  against gear backlash (``"ctc"``, ``"preload"``).
- :mod:`.hybrid_internal`: a hybrid law whose force loop acts on the internal forces only
  (``"hybrid-internal"``).
- :mod:`.wrench_profile`: desired platform wrenches over time.
"""

from rppm_opt.runtime.control.base import FEEDFORWARDS, Command, Controller, ControlState, Desired
from rppm_opt.runtime.control.ctc import (
    CTCController,
    CTCGains,
    PreloadCheck,
    PreloadController,
    PreloadSpec,
)
from rppm_opt.runtime.control.hybrid import FaultPolicy, HybridController, HybridGains
from rppm_opt.runtime.control.hybrid_internal import HybridInternalController
from rppm_opt.runtime.control.pid import PIDController, PIDGains
from rppm_opt.runtime.control.wrench_profile import (
    ConstantWrench,
    RampWrench,
    StepWrench,
    WrenchProfile,
)

__all__ = [
    "FEEDFORWARDS",
    "CTCController",
    "CTCGains",
    "Command",
    "ConstantWrench",
    "ControlState",
    "Controller",
    "Desired",
    "FaultPolicy",
    "HybridController",
    "HybridGains",
    "HybridInternalController",
    "PIDController",
    "PIDGains",
    "PreloadCheck",
    "PreloadController",
    "PreloadSpec",
    "RampWrench",
    "StepWrench",
    "WrenchProfile",
]
