"""The field-bus back-end: the loop over CANopen CiA 402 drives and I/O nodes.

- :mod:`.config`: the TOML configuration (bus, axes, load-cell and I/O nodes), checked;
- :mod:`.budget`: frames and bits per cycle against period and bitrate (classic CAN, FD);
- :mod:`.cia402`: the drive profile's state machine against the object dictionary;
- :mod:`.transport`: CANopen (canopen + python-can): PDOs, SYNC, NMT, heartbeat, EMCY;
- :mod:`.machine`: :class:`CanOpenMachine`, the :class:`~rppm_opt.runtime.machines.base.Machine`;
- :mod:`.bench`: simulated nodes on python-can's virtual bus, driven by the MuJoCo plant.

:func:`run_on_bus` runs a controller like :func:`rppm_opt.runtime.simulate`, on the virtual
bus (``machine="canopen-virtual"``) or on a real one (``machine="canopen"`` with a
configuration file).
"""

from __future__ import annotations

import itertools
from pathlib import Path

from rppm_opt.errors import BusConfigError
from rppm_opt.runtime.machines.canopen.budget import BusBudget, bus_budget, check_budget
from rppm_opt.runtime.machines.canopen.config import BusConfig, BusSettings, load_config
from rppm_opt.runtime.machines.canopen.machine import CanOpenMachine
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
    "run_on_bus",
]

#: The example lab configuration shipped with the package.
LAB_CONFIG = Path(__file__).parent / "lab.toml"

MACHINES = ("canopen-virtual", "canopen")
_channels = itertools.count()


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

    On the virtual bus the bench's plant is :class:`rppm_opt.runtime.machines.sim.machine.SimulatedMachine`
    with the same ``start``, ``seed``, ``plant``, ``sensors``, ``faults`` and
    ``external_wrench`` as :func:`rppm_opt.runtime.simulate` would use (its motors current-
    driven, and the bus's period of delay in place of the lab boards' latch latency:
    :meth:`VirtualBench.bus_sensors`), and the encoders are calibrated as the simulated
    machine's are.
    """
    from rppm_opt.planning.trajectory import start_pose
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


def run_on_bus(
    robot,
    controller="pid",
    trajectory="thesis",
    duration: float | None = 59.0,
    seed: int = 0,
    *,
    machine: str = "canopen-virtual",
    config: BusConfig | Path | str | None = None,
    overrun_burst: int | None = None,
    **kw,
):
    """Run ``controller`` on the machine over CANopen: :func:`rppm_opt.runtime.simulate`
    with ``machine`` (the other arguments are its own).

    ``overrun_burst`` defaults to None on the virtual bus (its cycles include the simulated
    nodes' work in the same process, so they are not held to the period) and to 20 on a
    real bus.

    Returns:
        The :class:`rppm_opt.runtime.loop.Run`; ``run.machine`` is the
        :class:`CanOpenMachine` (its ``bench`` on the virtual bus).
    """
    from rppm_opt.runtime.run import simulate

    if machine == "canopen" and overrun_burst is None:
        overrun_burst = 20
    return simulate(robot, controller, trajectory, duration, seed, machine=machine,
                    config=config, overrun_burst=overrun_burst, **kw)  # fmt: skip
