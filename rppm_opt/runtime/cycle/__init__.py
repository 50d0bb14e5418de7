"""The fused control cycle: the cycle's mathematics as one CasADi function.

- :mod:`.build`: assembles the function from the robot's compiled functions, the safety
  checks' bounds and the controller's symbolic law (asked through the controller's public
  interface, :meth:`~rppm_opt.runtime.control.base.Controller.symbolic_law`).
- :mod:`.fused`: :class:`~rppm_opt.runtime.cycle.fused.FusedCycle`, which runs it every
  cycle through preallocated buffers.
- :mod:`.codegen`: the function as generated C, compiled, cached and loaded.
"""

from rppm_opt.runtime.cycle.build import CycleFunction, build_cycle
from rppm_opt.runtime.cycle.fused import FusedCycle, supports_fused

__all__ = ["CycleFunction", "FusedCycle", "build_cycle", "supports_fused"]
