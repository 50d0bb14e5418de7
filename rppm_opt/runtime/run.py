"""One call to run a controller on the simulated RPPM: :func:`simulate`.

``simulate(robot, controller="pid", trajectory="thesis", duration=59.0, seed=0)`` builds
the MuJoCo machine at the mechanism's documented start pose, the controller and the
trajectory, runs the loop and returns the :class:`rppm_opt.runtime.loop.Run`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rppm_opt.models.joint_limits import JointLimits
from rppm_opt.planning.feedforward import ModelFeedforward
from rppm_opt.planning.trajectory import Hold, ThesisTrajectory, Trajectory, start_pose
from rppm_opt.runtime.control.base import FEEDFORWARDS, Controller
from rppm_opt.runtime.control.hybrid import HybridController
from rppm_opt.runtime.control.pid import PIDController
from rppm_opt.runtime.loop import ControlLoop, Run
from rppm_opt.runtime.machines.sim.machine import Faults, SensorParams, SimulatedMachine
from rppm_opt.runtime.machines.sim.plant import PlantParams

__all__ = ["make_controller", "make_trajectory", "simulate"]

#: Where :func:`simulate` runs: the simulated machine, or over CANopen.
MACHINES = ("sim", "canopen-virtual", "canopen")


_CONTROLLERS: dict[str, type[Controller]] = {"pid": PIDController, "hybrid": HybridController}


def make_controller(controller: str | Controller, feedforward: str | None = None) -> Controller:
    """A controller instance from a name (``"pid"``) or the instance itself.

    ``feedforward`` (``"desired"``, ``"measured"``, ``"model"``) is passed to a controller
    made by name; an instance must already have it.
    """
    if feedforward is not None and feedforward not in FEEDFORWARDS:
        raise ValueError(f"feedforward must be one of {FEEDFORWARDS}, not {feedforward!r}")
    if isinstance(controller, Controller):
        have = getattr(controller, "feedforward", None)
        if feedforward is not None and have != feedforward:
            raise ValueError(
                f"the controller instance has feedforward={have!r}; construct it with "
                f"feedforward={feedforward!r}"
            )
        return controller
    try:
        cls = _CONTROLLERS[controller]
    except KeyError:
        raise ValueError(
            f"unknown controller {controller!r}: choose one of {sorted(_CONTROLLERS)}"
        ) from None
    return cls() if feedforward is None else cls(feedforward=feedforward)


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
        raise ValueError(f"unknown trajectory {trajectory!r}: choose 'thesis' or 'hold'")
    return traj if speed == 1.0 else traj.scaled(speed)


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
    ``config``); :func:`rppm_opt.runtime.machines.canopen.run_on_bus` is this call with its defaults.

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
            model, injected faults and external load (see :mod:`rppm_opt.runtime.machines.sim.machine`).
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
            (:func:`rppm_opt.runtime.machines.canopen.make_bus_machine`; the period is the bus's).
        config: the bus configuration (a :class:`~rppm_opt.runtime.machines.canopen.BusConfig` or a
            TOML path; ``"canopen"`` needs one).
        bus_faults: bus-side faults injected on the virtual bus.

    Returns:
        The run; ``run.summary`` holds the figures of merit, ``run.log`` the cycles.
    """
    start = start if start is not None else start_pose(robot)
    plant = plant or PlantParams()
    wrench = None if external_wrench is None else _wrench(external_wrench)
    if machine not in MACHINES:
        raise ValueError(f"unknown machine {machine!r}: choose one of {list(MACHINES)}")
    if machine == "sim":
        m = SimulatedMachine(
            robot, start, seed=seed, plant=plant, sensors=sensors, faults=faults,
            external_wrench=wrench,
        )  # fmt: skip
        motor = plant.motor
    else:
        from rppm_opt.runtime.machines.canopen import make_bus_machine

        m = make_bus_machine(
            robot, machine, config, start=start, seed=seed, plant=plant, sensors=sensors,
            faults=faults, bus_faults=bus_faults, external_wrench=wrench,
        )  # fmt: skip
        period, motor = m.period, m.motor
    ctrl = make_controller(controller, feedforward)
    traj = make_trajectory(robot, trajectory, start, speed)
    if duration is not None and speed != 1.0:
        duration = duration / speed
    if getattr(ctrl, "feedforward", None) == "model" and not isinstance(traj, ModelFeedforward):
        horizon = duration if duration is not None else traj.duration
        traj = ModelFeedforward(
            traj, robot.dynamics(plant.mass), period, limits=feedforward_limits, horizon=horizon
        )

    def annotate(loop: ControlLoop) -> dict:
        extra = {"seed": seed, "start_pose": [start.x, start.y, start.phi], "speed": speed,
                 "machine": machine}  # fmt: skip
        if machine != "sim":
            extra["bus"] = m.budget.describe() if m.budget is not None else None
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


def _wrench(w):
    return w if callable(w) else np.asarray(w, dtype=float)
