"""The machine interface: every machine is a peer behind Machine, built by name in one place."""

from __future__ import annotations

import inspect

import pytest

import rppm_opt as ro
from rppm_opt.errors import InvalidSettingError
from rppm_opt.runtime.machines.base import Machine
from rppm_opt.runtime.machines.board import BoardMachine
from rppm_opt.runtime.machines.canopen import CanOpenMachine
from rppm_opt.runtime.machines.replay import ReplayMachine
from rppm_opt.runtime.machines.sim.machine import SimulatedMachine
from rppm_opt.runtime.run import MACHINES, make_machine

#: What the loop, homing and the fused cycle call on a machine.
INTERFACE = {
    "configure", "activate", "deactivate", "stop", "read", "write", "time", "advance",
    "latch_times", "truth", "summary", "amplifiers_enabled",
}  # fmt: skip


def test_the_interface_is_abstract_and_its_machines_concrete():
    """Machine cannot be built; the simulated, bus, replay and board machines implement
    all of it, and the bus machine is a peer of the board machine, not a hollowed one."""
    assert set(dir(Machine)) >= INTERFACE
    lifecycle_and_io = {"configure", "activate", "deactivate", "stop", "read", "write"}
    assert set(Machine.__abstractmethods__) >= lifecycle_and_io
    with pytest.raises(TypeError):
        Machine(("a",), None)
    for cls in (BoardMachine, SimulatedMachine, CanOpenMachine, ReplayMachine):
        assert issubclass(cls, Machine) and not inspect.isabstract(cls)
    assert not issubclass(CanOpenMachine, BoardMachine)
    assert not issubclass(ReplayMachine, BoardMachine)


def test_make_machine_builds_each_by_its_name():
    """``"sim"`` is the simulated machine (its motor the plant's), the CANopen names the bus
    machine with the bus's period; any other name is refused, naming the choices."""
    robot = ro.RPPM.preset("6bar")
    sim = make_machine(robot, "sim")
    assert type(sim) is SimulatedMachine and sim.period is None
    assert sim.motor is sim.plant.params.motor
    bus = make_machine(robot, "canopen-virtual")
    assert type(bus) is CanOpenMachine and bus.period == bus.config.bus.period
    assert set(MACHINES) == {"sim", "canopen-virtual", "canopen"}
    with pytest.raises(InvalidSettingError, match="canopen-virtual"):
        make_machine(robot, "mujoco")
