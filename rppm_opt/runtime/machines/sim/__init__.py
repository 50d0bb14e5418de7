"""The simulated machine: the MuJoCo plant (:mod:`.plant`) behind the board interface, with
the lab's sensor errors and injectable faults (:mod:`.machine`). Needs the ``sim`` extra."""

from rppm_opt.runtime.machines.sim.machine import Faults, SensorParams, SimulatedMachine
from rppm_opt.runtime.machines.sim.plant import Plant, PlantParams

__all__ = ["Faults", "Plant", "PlantParams", "SensorParams", "SimulatedMachine"]
