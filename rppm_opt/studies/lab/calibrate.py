"""The simulated machine against the lab's: the thesis's experiments, calibration, K_F sweep.

The thesis ran three experiments on the 6-bar of branches 1 and 2 along its test trajectory
(docs/reference.md sections 7 and 8), each reported as a handful of maxima with the joint or
wrist and the time at which they occur:

- ``"actuators"``: the PID on the three actuators alone, not coupled to the RPPM (e1, s2, e2);
- ``"pid"``: the same PID on the RPPM;
- ``"hybrid"``: the hybrid position/force law on the 1-DOR 6-bar (s1, e1, s2, e2), K_F = 0.875,
  zero desired wrist force.

:func:`run_experiment` runs one on a simulated machine, :func:`measured_figures` reads the
same maxima and their times off the run's log, and :func:`compare` puts them beside the
thesis's. The figures are what the loop itself senses (joint errors from the motor-side
encoders, platform errors from the FDS of the sensed joints, wrist forces from the cells in
the platform frame), as in the thesis.

Calibration (:func:`calibrate`): the parameters the thesis does not state (the gearheads'
Coulomb and viscous friction referred to the output, the effective backlash, the wrists'
friction) are found by a small list of candidates that minimises the sum over the calibration
figures of ``log(simulated / thesis)^2`` (a ratio error, so a 4 V and a 4 mm figure weigh
alike). Only the actuators-only and 6-bar PID runs enter it; the hybrid run is kept out and
validates (within a factor 2). Every run's figures are cached on disk, keyed by the
experiment and every parameter, so a repeated search costs nothing. The load-cell
conditioners are not calibrated: they are the data sheet's 220 Hz Butterworth filters
(:class:`~rppm_opt.runtime.machines.sim.machine.SensorParams`).

K_F sweep (:func:`kf_sweep`): the hybrid experiment (full trajectory) at each force gain,
with its largest joint error: the thesis's remark that above K_F ~ 1 the position errors
grow large is a statement about those errors, and this is how it is checked.

Clamp sweep (:func:`clamp_sweep`): the PID runs against the PID's integral clamp and the
hybrid run against its force term's clamp, two values the thesis does not state.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from rppm_opt.errors import InvalidSettingError
from rppm_opt.models.mass_params import MassParams
from rppm_opt.planning.feedforward import PASSIVE_FRICTION_RATE
from rppm_opt.planning.trajectory import Hold, ThesisTrajectory, start_pose
from rppm_opt.runtime.control.hybrid import HybridController, HybridGains
from rppm_opt.runtime.control.pid import PIDController, PIDGains
from rppm_opt.runtime.loop import ControlLoop, Run
from rppm_opt.runtime.machines.sim.machine import SensorParams, SimulatedMachine
from rppm_opt.runtime.machines.sim.plant import PlantParams
from rppm_opt.studies.cache import cached_row, digest, plain, store
from rppm_opt.studies.lab.experiments import (
    EXPERIMENTS,
)

__all__ = [
    "CLAMPS",
    "FF_KEYS",
    "KF_VALUES",
    "KNOWN_MISMATCHES",
    "PID_CLAMPS",
    "CalibrationResult",
    "ClampSweep",
    "ComparisonRow",
    "KFSweep",
    "Measured",
    "cached_figures",
    "cached_run",
    "calibrate",
    "clamp_sweep",
    "compare",
    "feedforward_comparison",
    "kf_sweep",
    "machine_params",
    "measured_figures",
    "run_experiment",
]


@dataclass(frozen=True)
class Measured:
    """A maximum read off a run: value, time (s into the trajectory) and joint/wrist."""

    value: float
    at_s: float
    where: str


def _argmax_abs(t: np.ndarray, block: np.ndarray, names) -> Measured:
    a = np.abs(np.nan_to_num(np.atleast_2d(block.T).T, nan=0.0))
    k = int(np.argmax(a))
    row, col = np.unravel_index(k, a.shape)
    return Measured(float(a[row, col]), float(t[row]), str(names[col]) if names else "")


def measured_figures(run: Run) -> dict[str, Measured]:
    """The thesis's figures of a run: each maximum with its time and joint or wrist.

    ``joint_error``: ``|q_d - q|`` (sensed q); ``voltage``: ``|V|`` sent; ``x_error``,
    ``y_error``, ``orientation_error``: desired minus FDS pose; ``wrist_force``: the largest
    cell reading (one axis of a wrist, platform frame); ``sensed_torque`` (hybrid): the
    largest sensed joint torque.
    """
    log = run.log_table
    t = log.column("t")
    joints = log.joints
    out = {
        "joint_error": _argmax_abs(t, log.block("qd") - log.block("q"), joints),
        "voltage": _argmax_abs(t, log.block("v"), joints),
    }
    pose_e = log.block("pose_d") - log.block("pose")
    for k, name in enumerate(("x_error", "y_error", "orientation_error")):
        out[name] = _argmax_abs(t, pose_e[:, k], None)
    frame = run.log
    wrists = [c[len("cell_") :] for c in frame.columns if c.startswith("cell_")]
    labels = [w.replace("_a", " x").replace("_b", " y") for w in wrists]
    out["wrist_force"] = _argmax_abs(t, log.block("cell"), labels)
    sensed = [c for c in frame.columns if c.startswith("tau_sensed_")]
    if sensed:
        block = frame[sensed].to_numpy()
        present = [k for k in range(block.shape[1]) if np.isfinite(block[:, k]).any()]
        names = [sensed[k][len("tau_sensed_") :] for k in present]
        out["sensed_torque"] = _argmax_abs(t, block[:, present], names)
    return out


def run_experiment(
    name: str,
    plant: PlantParams | None = None,
    sensors: SensorParams | None = None,
    duration: float = 59.0,
    seed: int = 0,
    kf: float = 0.875,
    trajectory: str = "thesis",
    force_limit_nm: float = HybridGains.force_limit_nm,
    integral_limit_nm: float = PIDGains.integral_limit_nm,
) -> Run:
    """Run the thesis experiment ``name`` (``"actuators"``, ``"pid"``, ``"hybrid"``).

    Args:
        name: a key of :data:`EXPERIMENTS`.
        plant, sensors: the simulated machine (default: the calibrated one).
        duration: run length, s (the thesis trajectory lasts 59 s).
        seed: seed of the sensors' random draws (homing error, noise).
        kf: the hybrid's force gain.
        trajectory: ``"thesis"`` (the test trajectory) or ``"hold"`` (rest at the start).
        force_limit_nm: the hybrid's clamp of its force term (:class:`HybridGains`; the
            thesis does not state one, see :func:`clamp_sweep`).
        integral_limit_nm: the PID's clamp of its integral term (:class:`PIDGains`; the
            thesis does not state one either).
    """
    from rppm_opt.models import RPPM

    if name not in EXPERIMENTS:
        raise InvalidSettingError(
            f"unknown experiment {name!r}: choose one of {sorted(EXPERIMENTS)}"
        )
    exp = EXPERIMENTS[name]
    robot = RPPM(mechanism="6bar", actuated=exp.actuated)
    plant = plant or PlantParams()
    start = start_pose(robot)
    machine = SimulatedMachine(
        robot, start, seed=seed, plant=plant, sensors=sensors, coupled=exp.coupled
    )
    if exp.controller == "pid":
        ctrl = PIDController(PIDGains(integral_limit_nm=integral_limit_nm))
    else:
        ctrl = HybridController(HybridGains(kf=kf, force_limit_nm=force_limit_nm))
    loop = ControlLoop(
        robot,
        machine,
        ctrl,
        ThesisTrajectory(start) if trajectory == "thesis" else Hold(start),
        duration=duration,
        motor=plant.motor,
        overrun_burst=None,
        start_guess=start,
    )
    return loop.run()


@dataclass(frozen=True)
class ComparisonRow:
    """One figure of one experiment: the thesis's and the simulator's, with times."""

    experiment: str
    quantity: str
    unit: str
    thesis: float
    thesis_at_s: float
    thesis_where: str
    sim: float
    sim_at_s: float
    sim_where: str
    factor: float

    @property
    def ratio(self) -> float:
        """Simulated / thesis."""
        return self.sim / self.thesis

    @property
    def within(self) -> bool:
        """True when the ratio lies within [1/factor, factor]."""
        return 1.0 / self.factor <= self.ratio <= self.factor


def compare(name: str, figures: dict[str, Measured]) -> list[ComparisonRow]:
    """The thesis's figures of experiment ``name`` beside ``figures`` (from a run)."""
    exp = EXPERIMENTS[name]
    rows = []
    for f in exp.figures:
        m = figures[f.quantity]
        rows.append(
            ComparisonRow(
                name,
                f.quantity,
                f.unit,
                f.value,
                f.at_s,
                f.where,
                m.value,
                m.at_s,
                m.where,
                exp.factor,
            )
        )
    return rows


def _key(
    name: str, plant, sensors, duration, seed, kf, force_limit_nm=None, integral_limit_nm=None
) -> str:
    """Digest of everything a run depends on: every field of the plant (masses, friction,
    backlash, motor) and of the sensors, the run's length, seed, force gain, the hybrid
    law's reading (``RUN_VERSION``) and, when they are not the defaults, the hybrid's and
    the PID's clamps."""
    machine = plain(plant)
    if name == "actuators":  # bare actuators carry no link: no rotor rides on one
        machine.pop("rotor_coupling", None)
    items = [name, machine, plain(sensors), float(duration), int(seed), float(kf)]
    if force_limit_nm is not None and force_limit_nm != HybridGains.force_limit_nm:
        items.append(float(force_limit_nm))
    if integral_limit_nm is not None and integral_limit_nm != PIDGains.integral_limit_nm:
        items.append(["integral_limit_nm", float(integral_limit_nm)])
    if name == "hybrid":
        items.append(["law", RUN_VERSION])
    return digest(items)


#: Stop reasons of a run cut short from outside (Ctrl-C, SIGTERM): its figures describe the
#: interruption, not the machine, and are never cached.
INTERRUPTED = ("interrupted", "terminated")

#: The hybrid law's reading the cached hybrid runs were made with: Eq. 3.14 with its
#: ``dt`` (``K_F`` in 1/s). Part of each hybrid run's cache key, so that no run of the
#: earlier per-cycle reading is ever read back as one of this law.
RUN_VERSION = "eq3.14-dt"


def cached_figures(
    name: str,
    plant: PlantParams | None = None,
    sensors: SensorParams | None = None,
    duration: float = 59.0,
    seed: int = 0,
    kf: float = 0.875,
    cache_dir: Path | str | None = None,
    force_limit_nm: float = HybridGains.force_limit_nm,
    integral_limit_nm: float = PIDGains.integral_limit_nm,
) -> dict[str, Measured]:
    """:func:`measured_figures` of :func:`run_experiment`, cached as JSON in ``cache_dir``."""
    return cached_run(name, plant, sensors, duration, seed, kf, cache_dir, force_limit_nm,
                      integral_limit_nm)[0]  # fmt: skip


def cached_run(
    name: str,
    plant: PlantParams | None = None,
    sensors: SensorParams | None = None,
    duration: float = 59.0,
    seed: int = 0,
    kf: float = 0.875,
    cache_dir: Path | str | None = None,
    force_limit_nm: float = HybridGains.force_limit_nm,
    integral_limit_nm: float = PIDGains.integral_limit_nm,
) -> tuple[dict[str, Measured], str]:
    """:func:`cached_figures` with the run's stop reason."""
    plant = plant or PlantParams()
    sensors = sensors or SensorParams()
    path = None
    if cache_dir is not None:
        key = _key(name, plant, sensors, duration, seed, kf, force_limit_nm, integral_limit_nm)
        path = Path(cache_dir) / f"{name}-{key}.json"
        if path.exists():
            data = json.loads(path.read_text())
            figs = {k: Measured(**v) for k, v in data["figures"].items()}
            return figs, data.get("stop_reason", "completed")
    run = run_experiment(name, plant, sensors, duration, seed, kf,
                         force_limit_nm=force_limit_nm,
                         integral_limit_nm=integral_limit_nm)  # fmt: skip
    figs = measured_figures(run)
    if path is not None and run.stop_reason not in INTERRUPTED:
        data = {
            "experiment": name,
            "plant": plain(plant),
            "sensors": plain(sensors),
            "duration": duration,
            "seed": seed,
            "kf": kf,
            "force_limit_nm": force_limit_nm,
            "integral_limit_nm": integral_limit_nm,
            "law": RUN_VERSION if name == "hybrid" else None,
            "stop_reason": run.stop_reason,
            "figures": {k: asdict(v) for k, v in figs.items()},
        }
        store(path, data)
    return figs, run.stop_reason


def ratio_cost(rows: list[ComparisonRow]) -> float:
    """Sum of ``log(sim / thesis)^2`` over the rows (a ratio error)."""
    return float(sum(np.log(max(r.ratio, 1e-9)) ** 2 for r in rows))


@dataclass
class CalibrationResult:
    """What :func:`calibrate` found: the best parameters, and every candidate tried.

    Attributes:
        best: the chosen parameters (:func:`machine_params`'s arguments).
        cost: their cost.
        rows: their comparison rows (both PID runs).
        candidates: every candidate scored, with its cost, in order.
        trail: ``(pass, stage, candidate, cost)`` of each entry of ``candidates`` (passes
            and stages from 1).
    """

    best: dict
    cost: float
    rows: list[ComparisonRow]
    candidates: list[tuple[dict, float]] = field(default_factory=list)
    trail: list[tuple[int, int, dict, float]] = field(default_factory=list)


#: The calibration's candidates. Stage 1, the actuators alone: every (gear_coulomb N m,
#: gear_viscous N m s/rad) of ``"friction"`` (a coarse grid, refined around its minimum).
#: Stage 2, the 6-bar with stage 1's best: every (backlash_rad, wrist_coulomb N m,
#: passive_coulomb N m) of ``"machine"``: backlash from rigid to the datasheet's 1 deg
#: bound times wrist friction from none to 0.3 N m, with the passive shoulder (s1 in the PID
#: run) a plain bearing; and, at rigid gears, a passive shoulder that drags 0.3 or 1 N m (its
#: unpowered drive left in place) with light wrists. ``"start"``: the backlash stage 1
#: holds on its first pass (the wrists are absent there). One 59 s run costs 15-25 s of a
#: core.
DEFAULT_GRID = {
    "friction": (
        (0.5, 0.3), (0.5, 0.5), (0.5, 0.8), (0.75, 0.3), (0.75, 0.5), (0.75, 0.8),
        (1.0, 0.15), (1.0, 0.3), (1.0, 0.5), (1.0, 0.8), (1.25, 0.15), (1.25, 0.3),
        (1.25, 0.5), (1.5, 0.15), (1.5, 0.3), (1.5, 0.5), (2.0, 0.15), (2.0, 0.3), (2.0, 0.5),
    ),
    "machine": tuple(
        (b, w, 0.005)
        for b in (0.0, 0.002, 0.005, 0.01, 0.0175)
        for w in (0.0, 0.005, 0.02, 0.1, 0.2, 0.3, 0.5)
    ) + tuple((0.0, w, p) for w in (0.005, 0.02) for p in (0.3, 1.0)),
    "start": {"backlash_rad": 0.002, "wrist_coulomb": 0.1},
}  # fmt: skip


def machine_params(
    gear_coulomb: float,
    gear_viscous: float,
    backlash_rad: float,
    wrist_coulomb: float,
    passive_coulomb: float | None = None,
    gear_efficiency: float | None = None,
) -> PlantParams:
    """The simulated machine with the calibrated parameters set (the others as
    :meth:`MassParams.calibrated`; None: its value)."""
    extra = {} if gear_efficiency is None else {"gear_efficiency": gear_efficiency}
    mass = MassParams.calibrated(
        gear_coulomb=gear_coulomb, gear_viscous=gear_viscous, wrist_coulomb=wrist_coulomb,
        passive_coulomb=passive_coulomb, **extra,
    )  # fmt: skip
    return PlantParams(mass=mass, backlash_rad=backlash_rad)


def calibrate(
    grid: dict | None = None,
    sensors: SensorParams | None = None,
    cache_dir: Path | str | None = None,
    seed: int = 0,
    progress=None,
    passes: int = 2,
) -> CalibrationResult:
    """Find the unstated machine parameters from the thesis's PID experiments.

    Two stages over lists of candidates (:data:`DEFAULT_GRID`), the hybrid run never used:

    1. the drives' friction (``gear_coulomb``, ``gear_viscous``) from the actuators-only
       run (its joint error, voltage and FDS x and orientation errors) over its first 40 s
       (every figure occurs before), the backlash held (the wrists are absent there);
    2. with the best friction, ``backlash_rad``, ``wrist_coulomb`` and ``passive_coulomb``
       (passive shoulders and elbows) from the 6-bar PID run (all six figures, full 59 s),
       scoring both runs' figures together.

    When stage 2 moves the backlash, stage 1 is repeated at the new backlash (and stage 2
    after it), up to ``passes`` times: a coordinate search that ends where neither stage
    moves. Runs already made come from the cache.

    Args:
        grid: ``{"friction": [(coulomb, viscous), ...], "machine": [(backlash, wrist,
            passive), ...], "start": {"backlash_rad": b, "wrist_coulomb": w}}``; missing
            keys: the default.
        sensors: the sensors (default ``SensorParams()``).
        cache_dir: where every run's figures are cached (None: no cache).
        seed: the runs' seed.
        progress: ``callback(stage, params, cost)`` after each candidate.
        passes: at most this many rounds of the two stages.

    Returns:
        The best parameters, their cost and rows, and every candidate with its cost (a
        candidate scored in two passes appears twice).
    """
    grid = {**DEFAULT_GRID, **(grid or {})}
    sensors = sensors or SensorParams()
    result = CalibrationResult({}, np.inf, [])
    held = dict(grid["start"])

    current_pass = [0]

    def score(stage, name, cand, duration, rows_before=()):
        figs = cached_figures(name, machine_params(**cand), sensors, duration, seed,
                              cache_dir=cache_dir)  # fmt: skip
        rows = list(rows_before) + compare(name, figs)
        cost = ratio_cost(rows)
        result.candidates.append((cand, cost))
        result.trail.append((current_pass[0], stage, cand, cost))
        if progress is not None:
            progress(stage, cand, cost)
        return cost, rows

    for k in range(max(1, passes)):
        current_pass[0] = k + 1
        best1, cost1, rows1 = None, np.inf, []
        for fr, damp in grid["friction"]:
            cand = {"gear_coulomb": fr, "gear_viscous": damp, **held}
            cost, rows = score(1, "actuators", cand, 40.0)
            if cost < cost1:
                best1, cost1, rows1 = cand, cost, rows
        best2, cost2, rows2 = None, np.inf, []
        for bl, wf, pc in grid["machine"]:
            cand = {**best1, "backlash_rad": bl, "wrist_coulomb": wf, "passive_coulomb": pc}
            cost, rows = score(2, "pid", cand, 59.0, rows1)
            if cost < cost2:
                best2, cost2, rows2 = cand, cost, rows
        result.best, result.cost, result.rows = best2, cost2, rows2
        if best2["backlash_rad"] == held["backlash_rad"]:
            break
        held["backlash_rad"] = best2["backlash_rad"]
    return result


#: The thesis figures the calibrated machine does not reproduce within their factor on every
#: sensor seed 0-3, as ``(experiment, quantity)``; the reasons, with the evidence, are in
#: docs/guide/simulated-machine.md ("What does not match"). Nothing was fitted to them.
KNOWN_MISMATCHES: frozenset[tuple[str, str]] = frozenset({("hybrid", "y_error")})


#: The force gains of :func:`kf_sweep`, 1/s (0.875: the thesis's).
KF_VALUES = (0.25, 0.5, 0.875, 1.0, 2.0, 10.0, 100.0, 875.0)


@dataclass
class KFSweep:
    """The hybrid experiment against its force gain.

    Attributes:
        kf: the gains tried, 1/s.
        rows: per gain, :func:`compare`'s rows of the hybrid run.
        stop_reasons: per gain, how the run ended.
        seed: the sensors' seed.
    """

    kf: np.ndarray
    rows: list[list[ComparisonRow]]
    stop_reasons: list[str]
    seed: int = 0

    def figure(self, quantity: str) -> np.ndarray:
        """Per gain, the run's largest ``quantity`` (a :func:`measured_figures` key)."""
        return np.array([next(r.sim for r in rs if r.quantity == quantity) for rs in self.rows])

    @property
    def joint_error(self) -> np.ndarray:
        """Per gain, the largest joint error of the run, rad."""
        return self.figure("joint_error")

    @property
    def thesis_joint_error(self) -> float:
        """The thesis's largest joint error of the hybrid run (at K_F = 0.875), rad."""
        return next(r.thesis for r in self.rows[0] if r.quantity == "joint_error")


def kf_sweep(
    kf_values=KF_VALUES,
    plant: PlantParams | None = None,
    sensors: SensorParams | None = None,
    seed: int = 0,
    duration: float = 59.0,
    cache_dir: Path | str | None = None,
    progress=None,
) -> KFSweep:
    """The hybrid experiment (the thesis trajectory, ``duration`` s) at each force gain.

    The thesis reports that above K_F ~ 1 the position errors grew large: a statement
    about the hybrid run's position errors, so the sweep measures them (the largest joint
    error of each run, and every other figure in ``rows``). Runs are cached as
    :func:`cached_figures`.

    Args:
        kf_values: the force gains, 1/s.
        plant, sensors: the machine (default: the calibrated one).
        seed: the sensors' seed.
        duration: run length, s.
        cache_dir: the runs' cache.
        progress: ``callback(kf, rows, stop_reason)`` after each run.
    """
    kfs = np.asarray(kf_values, dtype=float)
    rows, reasons = [], []
    for kf in kfs:
        figs, reason = cached_run("hybrid", plant, sensors, duration, seed, float(kf),
                                  cache_dir=cache_dir)  # fmt: skip
        rows.append(compare("hybrid", figs))
        reasons.append(reason)
        if progress is not None:
            progress(float(kf), rows[-1], reason)
    return KFSweep(kfs, rows, reasons, int(seed))


#: Clamps of the hybrid's force term tried by :func:`clamp_sweep`, N m (4.2: the default).
CLAMPS = (0.5, 1.0, 2.0, 4.2, 8.0)

#: Clamps of the PID's integral term tried by :func:`clamp_sweep`, N m (1.0: the default).
PID_CLAMPS = (0.25, 0.5, 1.0, 2.0, 4.0)


@dataclass
class ClampSweep:
    """A thesis run against the clamp of its controller's integral term.

    Attributes:
        clamps: the clamps tried, N m.
        seeds: the sensor seeds run at each clamp.
        rows: ``rows[i][k]``: :func:`compare`'s rows of clamp ``i``, seed ``k``.
        experiment: the run (``"hybrid"``: the force term's clamp; ``"pid"`` or
            ``"actuators"``: the PID's integral clamp).
    """

    clamps: np.ndarray
    seeds: tuple[int, ...]
    rows: list[list[list[ComparisonRow]]]
    experiment: str = "hybrid"

    @property
    def quantities(self) -> list[str]:
        """The hybrid figures, in the order of the last axis of :meth:`ratios`."""
        return [r.quantity for r in self.rows[0][0]]

    def ratios(self) -> np.ndarray:
        """(clamp, seed, figure) simulated / thesis."""
        return np.array([[[r.ratio for r in rs] for rs in per_seed] for per_seed in self.rows])

    def mean_ratios(self) -> np.ndarray:
        """(clamp, figure) geometric mean of :meth:`ratios` over the seeds."""
        return np.exp(np.log(self.ratios()).mean(axis=1))

    def within(self) -> np.ndarray:
        """(clamp, seed): every figure within its experiment's factor."""
        return np.array([[all(r.within for r in rs) for rs in per_seed] for per_seed in self.rows])


def clamp_sweep(
    clamps=None,
    plant: PlantParams | None = None,
    sensors: SensorParams | None = None,
    seeds=(0,),
    cache_dir: Path | str | None = None,
    progress=None,
    experiment: str = "hybrid",
) -> ClampSweep:
    """A thesis run at each clamp of its controller's integral, the other settings as run.

    Neither integral's clamp is a thesis value (the thesis states no clamp, leak or
    anti-windup): the PID's ``integral_limit_nm`` = 1.0 N m and the hybrid's
    ``force_limit_nm`` = 4.2 N m are this project's assumptions, and this sweep shows how
    much the thesis runs' figures depend on them (docs/guide/simulated-machine.md). Each
    run's figures are cached as :func:`cached_figures`.

    Args:
        clamps: the clamps, N m (None: :data:`CLAMPS` for the hybrid run,
            :data:`PID_CLAMPS` for the PID runs).
        plant, sensors: the machine (default: the calibrated one).
        seeds: sensor seeds (homing errors, cell offsets, noise) run at each clamp.
        cache_dir: the figures' cache.
        progress: ``callback(clamp, seed, rows)`` after each run.
        experiment: ``"hybrid"`` (:attr:`HybridGains.force_limit_nm`), ``"pid"`` or
            ``"actuators"`` (:attr:`PIDGains.integral_limit_nm`; the actuators' run over its
            first 40 s, as calibrated).
    """
    if experiment not in EXPERIMENTS:
        raise InvalidSettingError(
            f"unknown experiment {experiment!r}: choose one of {sorted(EXPERIMENTS)}"
        )
    if clamps is None:
        clamps = CLAMPS if experiment == "hybrid" else PID_CLAMPS
    values = np.asarray(clamps, dtype=float)
    if values.size == 0 or not np.all(np.isfinite(values) & (values > 0.0)):
        raise InvalidSettingError(f"clamps must be finite and > 0, got {values.tolist()!r}")
    duration = 40.0 if experiment == "actuators" else 59.0
    rows = []
    for c in values:
        per_seed = []
        for seed in seeds:
            which = "force_limit_nm" if experiment == "hybrid" else "integral_limit_nm"
            figs = cached_figures(experiment, plant, sensors, duration, int(seed),
                                  cache_dir=cache_dir, **{which: float(c)})  # fmt: skip
            per_seed.append(compare(experiment, figs))
            if progress is not None:
                progress(float(c), int(seed), per_seed[-1])
        rows.append(per_seed)
    return ClampSweep(values, tuple(int(s) for s in seeds), rows, experiment)


#: The figures of :func:`feedforward_comparison`, run-summary keys.
FF_KEYS = (
    "max_joint_error_rad",
    "max_x_error_m",
    "max_y_error_m",
    "max_orientation_error_rad",
    "max_voltage_v",
)


#: Further summary keys each :func:`feedforward_comparison` row carries when the run has them.
FF_EXTRA = ("max_wrist_force_n", "feedforward_max_ratio", "feedforward_status")


def feedforward_comparison(
    controller: str = "pid",
    speeds=(1.0, 2.0, 3.0),
    feedforwards=(None, "model"),
    duration: float = 59.0,
    plant: PlantParams | None = None,
    sensors: SensorParams | None = None,
    seed: int = 0,
    cache_dir: Path | str | None = None,
    progress=None,
) -> list[dict]:
    """Max joint and pose errors of a thesis experiment with and without the model's
    feed-forward, along the thesis trajectory run ``speed`` times faster.

    Args:
        controller: ``"pid"`` (6-bar e1, s2, e2) or ``"hybrid"`` (1-DOR 6-bar, K_F 0.875).
        speeds: trajectory speed factors (same path).
        feedforwards: ``None`` (the thesis's laws) and/or ``"model"``.
        duration: how much of the trajectory, in its own time (59 s: all of it).
        plant, sensors: the machine (default: the calibrated one).
        seed: the sensors' seed.
        cache_dir: where each row is cached as JSON (``feedforward-<key>.json``, keyed by
            every setting and the machine's parameters; None: no cache).
        progress: ``callback(row)`` called as each row is ready.

    Returns:
        One dict per (speed, feed-forward): the settings, the stop reason, :data:`FF_KEYS`
        and :data:`FF_EXTRA`, the run's wall time.

    Example (a notebook; the rows of the default machine are cached in the repository, so
    this returns at once)::

        rows = feedforward_comparison("pid", cache_dir="../benchmarks/calibration")
        rows += feedforward_comparison("hybrid", cache_dir="../benchmarks/calibration")
    """
    import time

    from rppm_opt.models import RPPM
    from rppm_opt.runtime.run import simulate

    if controller not in ("pid", "hybrid"):
        raise InvalidSettingError(f"controller must be 'pid' or 'hybrid', not {controller!r}")
    plant = plant or PlantParams()
    sensors = sensors or SensorParams()
    exp = EXPERIMENTS[controller]
    robot = RPPM(mechanism="6bar", actuated=exp.actuated)
    rows = []
    for speed in speeds:
        for ff in feedforwards:
            settings = ["feedforward", controller, float(speed), ff, float(duration),
                        plain(plant), plain(sensors), int(seed)]  # fmt: skip
            if ff == "model":  # the feed-forward's own setting (older rows: the model's band)
                settings.append(["passive_friction_rate", PASSIVE_FRICTION_RATE])
            if controller == "hybrid":
                settings.append(["law", RUN_VERSION])
            path, row = cached_row(cache_dir, "feedforward", settings)
            if row is not None:
                rows.append(row)
                if progress is not None:
                    progress(row)
                continue
            if controller == "hybrid":
                ctrl, kw = HybridController(feedforward=ff or "desired"), {}
            else:
                ctrl, kw = "pid", {"feedforward": ff}
            t0 = time.perf_counter()
            run = simulate(robot, ctrl, "thesis", duration=duration, seed=seed, speed=speed,
                           plant=plant, sensors=sensors, overrun_burst=None, **kw)  # fmt: skip
            s = run.summary
            row = {"controller": controller, "speed": float(speed), "feedforward": ff or "none",
                   "duration_trajectory_s": float(duration), "stop": s["stop_reason"]}  # fmt: skip
            row.update({k: s[k] for k in FF_KEYS})
            row.update({k: s[k] for k in FF_EXTRA if k in s})
            row["wall_s"] = time.perf_counter() - t0
            rows.append(row)
            if path is not None and row["stop"] not in INTERRUPTED:
                store(path, {"machine": {"plant": repr(plant), "sensors": repr(sensors)},
                              "seed": seed, "row": row})  # fmt: skip
            if progress is not None:
                progress(row)
    return rows
