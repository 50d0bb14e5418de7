"""The field-bus back-end: the loop over CANopen CiA 402 drives and I/O nodes.

- :mod:`.config`: the TOML configuration (bus, axes, load-cell and I/O nodes), checked;
- :mod:`.budget`: frames and bits per cycle against period and bitrate (classic CAN, FD);
- :mod:`.cia402`: the drive profile's state machine against the object dictionary;
- :mod:`.transport`: CANopen (canopen + python-can): PDOs, SYNC, NMT, heartbeat, EMCY;
- :mod:`.machine`: :class:`CanOpenMachine`, a :class:`~rppm_opt.runtime.machines.base.Machine`;
- :mod:`.virtual_nodes`: simulated nodes on python-can's virtual bus, driven by the MuJoCo
  plant.

Data files: ``lab.toml``, the example configuration of the thesis's 6-bar
(:data:`LAB_CONFIG`), and ``eds/``, the electronic data sheets of the simulated CiA 402
drive and CiA 401 I/O node. The package needs canopen and python-can (the ``bus`` extra);
the virtual bench (:class:`VirtualBench`, :class:`BusFaults`, ``machine="canopen-virtual"``)
also needs the simulated machine (the ``sim`` extra) and is imported on first use, so that
a real bus runs without MuJoCo.

:func:`make_bus_machine` builds the machine (:func:`rppm_opt.runtime.run.make_machine` calls
it for ``machine="canopen-virtual"`` and ``"canopen"``);
:func:`rppm_opt.runtime.run.run_on_bus` runs a controller like
:func:`rppm_opt.runtime.simulate`, on the virtual bus or on a real one (``machine="canopen"``
with a configuration file).
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import TYPE_CHECKING

from rppm_opt.errors import BusConfigError
from rppm_opt.runtime.machines.canopen.budget import BusBudget, bus_budget, check_budget
from rppm_opt.runtime.machines.canopen.config import BusConfig, BusSettings, load_config
from rppm_opt.runtime.machines.canopen.machine import CanOpenMachine

if TYPE_CHECKING:
    from rppm_opt.runtime.machines.canopen.virtual_nodes import BusFaults, VirtualBench

__all__ = [
    "LAB_CONFIG",
    "BusBudget",
    "BusConfig",
    "BusFaults",
    "BusSettings",
    "CanOpenMachine",
    "VirtualBench",
    "bus_budget",
    "check_budget",
    "load_config",
    "make_bus_machine",
]

#: The example lab configuration shipped with the package.
LAB_CONFIG = Path(__file__).parent / "lab.toml"

MACHINES = ("canopen-virtual", "canopen")
_channels = itertools.count()

#: The virtual bench's names, imported on first use: they need the simulated machine.
_VIRTUAL = ("BusFaults", "VirtualBench")


def __getattr__(name: str):
    if name not in _VIRTUAL:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from rppm_opt.runtime.machines.canopen import virtual_nodes

    value = getattr(virtual_nodes, name)
    globals()[name] = value
    return value


def make_bus_machine(
    robot,
    machine: str = "canopen-virtual",
    config: BusConfig | Path | str | None = None,
    *,
    start=None,
    seed: int = 0,
    plant=None,
    sensors=None,
    faults=None,
    bus_faults: BusFaults | None = None,
    external_wrench=None,
) -> CanOpenMachine:
    """A :class:`CanOpenMachine`: on a virtual bus with its bench, or on the configured bus.

    On the virtual bus the bench's plant is
    :class:`rppm_opt.runtime.machines.sim.machine.SimulatedMachine` with the same ``start``,
    ``seed``, ``plant``, ``sensors``, ``faults`` and ``external_wrench`` as
    :func:`rppm_opt.runtime.simulate` would use (its motors current-driven, and the bus's
    period of delay in place of the lab boards' latch latency:
    :meth:`VirtualBench.bus_sensors`), and the encoders are calibrated as the simulated
    machine's are.
    """
    from rppm_opt.planning.trajectory import start_pose
    from rppm_opt.runtime.machines.canopen.virtual_nodes import VirtualBench
    from rppm_opt.runtime.machines.sim.machine import SimulatedMachine
    from rppm_opt.runtime.machines.sim.plant import PlantParams

    if machine not in MACHINES:
        raise BusConfigError(f"machine = {machine!r}: choose one of {list(MACHINES)}")
    if isinstance(config, (str, Path)):
        config = load_config(config)
    if machine == "canopen":
        if config is None:
            raise BusConfigError("machine = 'canopen' needs a configuration file (--config)")
        return CanOpenMachine(robot, config)
    if config is None:
        config = BusConfig.virtual(robot, channel=f"rppm-virtual-{next(_channels)}")
    elif config.bus.interface != "virtual":
        raise BusConfigError(
            f"machine = 'canopen-virtual' runs on the virtual bus; the configuration says "
            f"interface = {config.bus.interface!r}"
        )
    config = config.for_robot(robot)
    start = start if start is not None else start_pose(robot)
    plant = plant or PlantParams()
    sim = SimulatedMachine(
        robot,
        start,
        seed=seed,
        plant=VirtualBench.current_driven(plant),
        sensors=VirtualBench.bus_sensors(sensors),
        faults=faults,
        external_wrench=external_wrench,
    )
    bench = VirtualBench(sim, config, bus_faults)
    return CanOpenMachine(
        robot, config, calibrations=sim.calibrations, motor=plant.motor, bench=bench
    )
