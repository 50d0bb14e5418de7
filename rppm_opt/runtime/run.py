"""One call to run a controller on the simulated RPPM: :func:`simulate`.

``simulate(robot, controller="pid", trajectory="thesis", duration=59.0, seed=0)`` builds
the MuJoCo machine at the mechanism's documented start pose, the controller and the
trajectory, runs the loop and returns the :class:`rppm_opt.runtime.loop.Run`.

:func:`make_machine` is the one place a machine is built from its name (``"sim"``,
``"canopen-virtual"``, ``"canopen"``), each through its own package's factory;
:func:`make_controller` and :func:`make_trajectory` do the same for the controller and the
trajectory.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rppm_opt.errors import InvalidInputError, InvalidSettingError
from rppm_opt.models.joint_limits import JointLimits
from rppm_opt.planning.feedforward import ModelFeedforward
from rppm_opt.planning.trajectory import Hold, ThesisTrajectory, Trajectory, start_pose
from rppm_opt.runtime.control.base import FEEDFORWARDS, Controller
from rppm_opt.runtime.control.ctc import CTCController, PreloadController
from rppm_opt.runtime.control.hybrid import HybridController
from rppm_opt.runtime.control.hybrid_internal import HybridInternalController
from rppm_opt.runtime.control.mpc import MPCController
from rppm_opt.runtime.control.pid import PIDController
from rppm_opt.runtime.loop import ControlLoop, Run
from rppm_opt.runtime.machines.base import Machine

if TYPE_CHECKING:
    from rppm_opt.runtime.machines.canopen.config import BusConfig
    from rppm_opt.runtime.machines.sim.machine import Faults, SensorParams
    from rppm_opt.runtime.machines.sim.plant import PlantParams

__all__ = [
    "controller_names",
    "make_controller",
    "make_machine",
    "make_trajectory",
    "run_on_bus",
    "simulate",
]


def _simulated(robot, name, *, start, seed, plant, sensors, faults, external_wrench, **_):
    from rppm_opt.runtime.machines.sim.machine import SimulatedMachine

    return SimulatedMachine(
        robot, start, seed=seed, plant=plant, sensors=sensors, faults=faults,
        external_wrench=external_wrench,
    )  # fmt: skip


def _on_bus(robot, name, *, config, **options):
    from rppm_opt.runtime.machines.canopen import make_bus_machine

    return make_bus_machine(robot, name, config, **options)


#: Each machine's factory, by the name :func:`simulate` takes.
_MACHINES = {"sim": _simulated, "canopen-virtual": _on_bus, "canopen": _on_bus}

#: Where :func:`simulate` runs: the simulated machine, or over CANopen.
MACHINES = tuple(_MACHINES)


_CONTROLLERS: dict[str, type[Controller]] = {
    "pid": PIDController,
    "hybrid": HybridController,
    "ctc": CTCController,
    "preload": PreloadController,
    "hybrid-internal": HybridInternalController,
    "mpc": MPCController,
}


def make_controller(controller: str | Controller, feedforward: str | None = None) -> Controller:
    """A controller instance from a name (``"pid"``) or the instance itself.

    ``feedforward`` (``"desired"``, ``"measured"``, ``"model"``) is passed to a controller
    made by name; an instance must already have it.
    """
    if feedforward is not None and feedforward not in FEEDFORWARDS:
        raise InvalidSettingError(f"feedforward must be one of {FEEDFORWARDS}, not {feedforward!r}")
    if isinstance(controller, Controller):
        have = getattr(controller, "feedforward", None)
        if feedforward is not None and have != feedforward:
            raise InvalidInputError(
                f"the controller instance has feedforward={have!r}; construct it with "
                f"feedforward={feedforward!r}"
            )
        return controller
    try:
        cls = _CONTROLLERS[controller]
    except KeyError:
        raise InvalidSettingError(
            f"unknown controller {controller!r}: choose one of {sorted(_CONTROLLERS)}"
        ) from None
    return cls() if feedforward is None else cls(feedforward=feedforward)


def controller_names() -> tuple[str, ...]:
    """The names :func:`make_controller` (and ``simulate(controller=...)``) takes."""
    return tuple(sorted(_CONTROLLERS))


def register_controller(name: str, cls: type[Controller]) -> None:
    """Make ``simulate(controller=name)`` build ``cls()`` (the hybrid controller uses this)."""
    _CONTROLLERS[name] = cls


def make_trajectory(robot, trajectory: str | Trajectory, start, speed: float = 1.0) -> Trajectory:
    """``"thesis"``, ``"hold"`` or a :class:`Trajectory` instance, run ``speed`` times faster."""
    if isinstance(trajectory, Trajectory):
        traj = trajectory
    elif trajectory == "thesis":
        traj = ThesisTrajectory(start, planar=robot.mechanism != "5bar")
    elif trajectory == "hold":
        traj = Hold(None)
    else:
        raise InvalidSettingError(
            f"unknown trajectory {trajectory!r}: choose 'thesis', 'hold' or a Trajectory"
        )
    return traj if speed == 1.0 else traj.scaled(speed)


def make_machine(
    robot,
    machine: str = "sim",
    *,
    start=None,
    seed: int = 0,
    plant: PlantParams | None = None,
    sensors: SensorParams | None = None,
    faults: Faults | None = None,
    external_wrench=None,
    config=None,
    bus_faults=None,
) -> Machine:
    """The machine named ``machine``, built by its package's factory.

    - ``"sim"``: :class:`~rppm_opt.runtime.machines.sim.machine.SimulatedMachine` resting
      at ``start``, with ``seed``, ``plant``, ``sensors``, ``faults`` and
      ``external_wrench``;
    - ``"canopen-virtual"``: :func:`rppm_opt.runtime.machines.canopen.make_bus_machine` on
      the virtual bus, its nodes driven by that same simulated machine (``bus_faults``
      injected on the bus; ``config`` optional);
    - ``"canopen"``: the same factory on the real bus ``config`` describes.

    Args:
        robot: the :class:`rppm_opt.RPPM`.
        machine: one of :data:`MACHINES`.
        start: the homed pose (default: the mechanism's documented start pose).
        external_wrench: (fx, fy, mz) on the platform, constant or a function of time.

    Raises:
        InvalidSettingError: ``machine`` is not one of :data:`MACHINES`.
        BusConfigError: the bus configuration does not fit ``machine``.
    """
    try:
        factory = _MACHINES[machine]
    except (KeyError, TypeError):
        raise InvalidSettingError(
            f"unknown machine {machine!r}: choose one of {list(MACHINES)}"
        ) from None
    return factory(
        robot, machine, start=start if start is not None else start_pose(robot), seed=seed,
        plant=plant, sensors=sensors, faults=faults, config=config, bus_faults=bus_faults,
        external_wrench=None if external_wrench is None else _wrench(external_wrench),
    )  # fmt: skip


def simulate(
    robot,
    controller: str | Controller = "pid",
    trajectory: str | Trajectory = "thesis",
    duration: float | None = 59.0,
    seed: int = 0,
    *,
    start=None,
    period: float = 1e-3,
    plant: PlantParams | None = None,
    sensors: SensorParams | None = None,
    faults: Faults | None = None,
    external_wrench=None,
    limits: JointLimits | None = None,
    overrun_burst: int | None = 20,
    out_dir: Path | str | None = None,
    progress=None,
    feedforward: str | None = None,
    speed: float = 1.0,
    feedforward_limits=4.2,
    fused: bool | None = None,
    cycle_backend: str = "casadi",
    machine: str = "sim",
    config=None,
    bus_faults=None,
) -> Run:
    """Run ``controller`` on the simulated ``robot`` along ``trajectory``.

    The same run goes over CANopen with ``machine="canopen-virtual"`` (simulated CiA 402
    drives on a virtual bus over the same plant) or ``"canopen"`` (a real bus described by
    ``config``); :func:`run_on_bus` is this call with its defaults.

    Args:
        robot: any :class:`rppm_opt.RPPM` (mechanism and actuation layout).
        controller: ``"pid"`` or a :class:`rppm_opt.runtime.control.base.Controller`.
        trajectory: ``"thesis"``, ``"hold"`` or a :class:`Trajectory`.
        duration: run length, s (None: the trajectory's own).
        seed: seed of every random draw of the simulated sensors.
        start: the homed pose the machine starts at (default: the mechanism's documented
            start pose, :data:`rppm_opt.planning.trajectory.START_POSES`).
        period: control period, s.
        plant, sensors, faults, external_wrench: the simulated machine's parameters, error
            model, injected faults and external load (see
            :mod:`rppm_opt.runtime.machines.sim.machine`).
        limits: joint travel checked by the loop (default: the lab machine's).
        overrun_burst: consecutive overruns that trip the loop (None: never trip).
        out_dir: write ``log.parquet`` and ``summary.json`` there at the stop.
        progress: ``callback(cycle, cycles)`` called every 250 cycles.
        feedforward: the controller's feed-forward (``"model"``: the model's inverse
            dynamics of the desired motion, :mod:`rppm_opt.planning.feedforward`, with the
            plant's own mass parameters); None: the controller's default.
        speed: run the trajectory this many times faster along the same path; ``duration``
            is then in the trajectory's own time (the run lasts ``duration / speed``).
        feedforward_limits: torque limits the feed-forward is checked against, N m.
        fused, cycle_backend: how the loop runs its cycle
            (:class:`~rppm_opt.runtime.loop.ControlLoop`): fused into one CasADi
            function (default where the controller allows it) or step by step, the fused
            function in-process (``"casadi"``) or as generated C (``"c"``).
        machine: ``"sim"`` (the simulated machine), ``"canopen-virtual"`` or ``"canopen"``
            (:func:`make_machine`; on the bus the period is the bus's).
        config: the bus configuration (a :class:`~rppm_opt.runtime.machines.canopen.BusConfig` or a
            TOML path; ``"canopen"`` needs one).
        bus_faults: bus-side faults injected on the virtual bus.

    Returns:
        The run; ``run.summary`` holds the figures of merit, ``run.log`` the cycles. Once
        the cycles start nothing is raised: a safety trip, Ctrl-C, a signal or any other
        exception (a bus fault, an unreachable desired pose) stops the machine and is the
        run's ``stop_reason`` (the exception in ``run.error``).

    Raises:
        InvalidSettingError: an unknown ``controller``, ``trajectory``, ``machine`` or
            ``feedforward``; a non-positive safety bound; no ``duration``
            for a trajectory without an end; ``fused=True`` for a controller with its own
            ``compute()``.
        InvalidInputError: a controller instance whose feed-forward is not
            ``feedforward``.
        PathError: a non-positive ``speed``.
        UnreachablePoseError, SingularPoseError: a ``start`` pose the machine cannot take.
        PlantParameterError, MassParamsError: impossible plant or sensor parameters.
        BusConfigError: a bus configuration that is malformed, missing for ``"canopen"``
            or not virtual for ``"canopen-virtual"`` (:class:`BusBudgetError`: its frames do
            not fit the period).
        HardwareError: a bus whose axes do not match (``"canopen"``).
        LogDirectoryError: an ``out_dir`` that cannot be created or written.
    """
    start = start if start is not None else start_pose(robot)
    if plant is None:
        from rppm_opt.runtime.machines.sim.plant import PlantParams

        plant = PlantParams()
    m = make_machine(
        robot, machine, start=start, seed=seed, plant=plant, sensors=sensors, faults=faults,
        external_wrench=external_wrench, config=config, bus_faults=bus_faults,
    )  # fmt: skip
    if m.period is not None:  # a bus's SYNC period
        period = m.period
    motor = m.motor
    ctrl = make_controller(controller, feedforward)
    traj = make_trajectory(robot, trajectory, start, speed)
    if duration is not None and speed != 1.0:
        duration = duration / speed
    ctrl.require_run(robot, period, motor, traj.starting_at(start), duration)
    if getattr(ctrl, "feedforward", None) == "model" and not isinstance(traj, ModelFeedforward):
        horizon = duration if duration is not None else traj.duration
        traj = ModelFeedforward(
            traj, robot.dynamics(plant.mass), period, limits=feedforward_limits, horizon=horizon
        )

    def annotate(loop: ControlLoop) -> dict:
        extra = {"seed": seed, "start_pose": [start.x, start.y, start.phi], "speed": speed,
                 "machine": machine}  # fmt: skip
        extra.update(m.summary())
        table = getattr(loop.trajectory, "table", None)
        if table is not None:
            extra["feedforward_status"] = table.status
            extra["feedforward_exceeded_at_s"] = table.exceeded_at
            extra["feedforward_exceeded_joint"] = table.exceeded_joint
            extra["feedforward_max_ratio"] = table.max_ratio
        return extra

    loop = ControlLoop(
        robot,
        m,
        ctrl,
        traj,
        duration=duration,
        period=period,
        motor=motor,
        limits=limits,
        overrun_burst=overrun_burst,
        start_guess=start,
        out_dir=out_dir,
        fused=fused,
        cycle_backend=cycle_backend,
        annotate=annotate,
    )
    return loop.run(progress)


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
) -> Run:
    """Run ``controller`` on the machine over CANopen: :func:`simulate` with ``machine``
    (the other arguments are its own).

    ``overrun_burst`` defaults to None on the virtual bus (its cycles include the simulated
    nodes' work in the same process, so they are not held to the period) and to 20 on a
    real bus.

    Returns:
        The :class:`rppm_opt.runtime.loop.Run`; ``run.machine`` is the
        :class:`~rppm_opt.runtime.machines.canopen.CanOpenMachine` (its ``bench`` on the
        virtual bus).
    """
    if machine == "canopen" and overrun_burst is None:
        overrun_burst = 20
    return simulate(robot, controller, trajectory, duration, seed, machine=machine,
                    config=config, overrun_burst=overrun_burst, **kw)  # fmt: skip


def _wrench(w):
    return w if callable(w) else np.asarray(w, dtype=float)
