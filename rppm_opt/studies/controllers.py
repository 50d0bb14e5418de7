"""The controllers of the loop side by side: the thesis's laws against the model-based ones.

Three studies on the simulated machine (the calibrated one by default):

- :func:`controller_comparison`: the thesis trajectory on the thesis's 6-bar layouts
  (``"6bar"``: e1 s2 e2, the PID's; ``"6bar-1dor"``: s1 e1 s2 e2, the hybrid's) and the
  8-bar with all six joints actuated (``"8bar-3dor"``), at 1x, 2x and 3x the thesis's speed,
  for every controller of :data:`CONTROLLERS`: max joint error, max x / y / orientation
  error, max wrist force, peak drive command / limit, the stop (a safety trip by name) and
  the cycle's compute time p50 / p99. Each row is cached as JSON keyed by every setting
  and the machine's parameters (as :func:`rppm_opt.studies.lab.calibrate.feedforward_comparison`).
- :func:`preload_backlash`: ``"ctc"`` with and without the internal preload on a machine
  with the data sheet's 1 deg of gear play, errors against the simulator's true pose (the
  encoders sit on the motor side, so the loop's own pose does not see the play).
- :func:`internal_force_hold`: the thesis's hybrid law against ``"hybrid-internal"``
  holding a commanded internal force, and separately an external platform load, with the
  wrist-force error of each (:func:`wrist_force_errors`, one reference for both laws).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from rppm_opt.errors import InvalidSettingError
from rppm_opt.planning.trajectory import start_pose
from rppm_opt.runtime.machines.sim.machine import SensorParams
from rppm_opt.runtime.machines.sim.plant import PlantParams
from rppm_opt.studies.cache import cached_row, plain, store

__all__ = [
    "CONTROLLERS",
    "LAYOUTS",
    "ROW_KEYS",
    "controller_comparison",
    "internal_force_hold",
    "make",
    "preload_backlash",
    "run_case",
    "settled_errors",
    "wrist_force_errors",
]

#: The comparison's layouts: the thesis's PID 6-bar, its hybrid 1-DOR 6-bar, the 8-bar all six.
LAYOUTS = ("6bar", "6bar-1dor", "8bar-3dor")

#: The comparison's controllers: ``(label, registered name, feed-forward)``.
CONTROLLERS = (
    ("pid", "pid", None),
    ("pid+ff", "pid", "model"),
    ("hybrid", "hybrid", None),
    ("hybrid+ff", "hybrid", "model"),
    ("ctc", "ctc", None),
    ("preload", "preload", None),
    ("hybrid-internal", "hybrid-internal", None),
    ("mpc", "mpc", None),
)

#: The summary keys each comparison row carries.
ROW_KEYS = (
    "max_joint_error_rad",
    "max_x_error_m",
    "max_y_error_m",
    "max_orientation_error_rad",
    "max_wrist_force_n",
    "max_voltage_v",
    "true_max_position_error_m",
    "true_max_orientation_error_rad",
)

#: The drives' command limit the peak command is divided by, N m (docs/reference.md).
TORQUE_LIMIT_NM = 4.2


def make(name: str, feedforward: str | None = None):
    """The controller registered as ``name`` (the comparison's settings), or None where it is
    not registered (``"mpc"`` before it exists)."""
    from rppm_opt.runtime.run import controller_names, make_controller

    if name not in controller_names():
        return None
    if name == "hybrid":
        from rppm_opt.runtime.control.hybrid import HybridController

        return HybridController(feedforward=feedforward or "desired")
    return make_controller(name, feedforward)


def run_case(controller, layout: str, speed: float = 1.0, duration: float = 59.0,
             plant: PlantParams | None = None, sensors: SensorParams | None = None,
             seed: int = 0, feedforward: str | None = None, trajectory="thesis", **kw):  # fmt: skip
    """One run of the comparison (a :class:`~rppm_opt.runtime.loop.Run`): ``controller`` a
    name or an instance, on the preset ``layout``, the trajectory ``speed`` times faster,
    ``duration`` in its own time."""
    from rppm_opt.models import RPPM
    from rppm_opt.runtime.run import simulate

    robot = RPPM.preset(layout)
    ctrl = make(controller, feedforward) if isinstance(controller, str) else controller
    if ctrl is None:
        raise InvalidSettingError(f"no controller registered as {controller!r}")
    ff = {"feedforward": feedforward} if feedforward and controller == "pid" else {}
    return simulate(robot, ctrl, trajectory, duration=duration, seed=seed, speed=speed,
                    plant=plant or PlantParams(), sensors=sensors or SensorParams(),
                    overrun_burst=None, **ff, **kw)  # fmt: skip


#: Start of the settled maxima, s of run time: in a redundant layout the pose the loop rebases
#: the trajectory on at activation differs from its first tracked FDS pose (the sensed
#: joints are inconsistent by their homing errors), an error every controller starts from.
SETTLE_S = 1.0


def settled_errors(log, settle_s: float = SETTLE_S) -> dict:
    """The max joint and pose errors (the loop's own) from ``settle_s`` on."""
    t = log.column("t")
    k = t >= settle_s
    e = np.abs(log.block("qd") - log.block("q"))[k]
    pe = np.abs(log.block("pose_d") - log.block("pose"))[k]
    if not k.any():
        keys = ("settled_joint_error_rad", "settled_x_error_m", "settled_y_error_m",
                "settled_orientation_error_rad")  # fmt: skip
        return dict.fromkeys(keys, float("nan"))
    return {
        "settled_joint_error_rad": float(np.nanmax(e)),
        "settled_x_error_m": float(np.nanmax(pe[:, 0])),
        "settled_y_error_m": float(np.nanmax(pe[:, 1])),
        "settled_orientation_error_rad": float(np.nanmax(pe[:, 2])),
    }


def _row(label: str, layout: str, speed: float, duration: float, run, wall: float) -> dict:
    s = run.summary
    row = {"controller": label, "layout": layout, "speed": float(speed),
           "duration_trajectory_s": float(duration), "stop": s["stop_reason"],
           "stop_detail": s.get("stop_detail", "")}  # fmt: skip
    row.update({k: s.get(k) for k in ROW_KEYS})
    row["peak_command_ratio"] = float(s.get("max_torque_nm", float("nan"))) / TORQUE_LIMIT_NM
    cu = s.get("cycle_compute_us", {})
    row["compute_p50_us"], row["compute_p99_us"] = cu.get("p50"), cu.get("p99")
    if run.log_table.rows:
        row.update(settled_errors(run.log_table))
    row["wall_s"] = wall
    return row


def controller_comparison(
    controllers=None,
    layouts=LAYOUTS,
    speeds=(1.0, 2.0, 3.0),
    duration: float = 59.0,
    plant: PlantParams | None = None,
    sensors: SensorParams | None = None,
    seed: int = 0,
    cache_dir: Path | str | None = None,
    progress=None,
) -> list[dict]:
    """The comparison table (module docstring), one dict per (layout, speed, controller).

    Args:
        controllers: labels of :data:`CONTROLLERS` (default all registered ones).
        layouts: preset names.
        speeds: trajectory speed factors (the same path).
        duration: how much of the trajectory, in its own time (59 s: all of it).
        plant, sensors: the machine (default: the calibrated one).
        seed: the sensors' seed.
        cache_dir: where each row is cached (``controllers-<key>.json``; None: no cache).
        progress: ``callback(row)`` as each row is ready.

    A controller that cannot run on a layout (the preload on a non-redundant one) gives a
    row whose ``stop`` is ``"not_applicable"`` and whose ``stop_detail`` says why.
    """
    from rppm_opt.errors import RPPMError

    table = {c[0]: c for c in CONTROLLERS}
    labels = tuple(controllers) if controllers is not None else tuple(table)
    for lab in labels:
        if lab not in table:
            raise InvalidSettingError(f"unknown controller {lab!r}: choose from {sorted(table)}")
    plant = plant or PlantParams()
    sensors = sensors or SensorParams()
    rows = []
    for layout in layouts:
        for speed in speeds:
            for lab in labels:
                _, name, ff = table[lab]
                settings = ["controllers", lab, layout, float(speed), float(duration),
                            plain(plant), plain(sensors), int(seed)]  # fmt: skip
                path, row = cached_row(cache_dir, "controllers", settings)
                if row is not None:
                    rows.append(row)
                    if progress is not None:
                        progress(row)
                    continue
                ctrl = make(name, ff)
                if ctrl is None:
                    continue  # not registered (yet)
                t0 = time.perf_counter()
                try:
                    run = run_case(ctrl, layout, speed, duration, plant, sensors, seed, ff)
                except RPPMError as exc:  # refused before the run: a named reason
                    row = {"controller": lab, "layout": layout, "speed": float(speed),
                           "duration_trajectory_s": float(duration), "stop": "not_applicable",
                           "stop_detail": f"{type(exc).__name__}: {exc}"}  # fmt: skip
                else:
                    row = _row(lab, layout, speed, duration, run, time.perf_counter() - t0)
                rows.append(row)
                if path is not None:
                    store(path, {"machine": {"plant": repr(plant), "sensors": repr(sensors)},
                                 "seed": seed, "row": row})  # fmt: skip
                if progress is not None:
                    progress(row)
    return rows


def preload_backlash(
    layout: str = "8bar-3dor",
    speeds=(1.0,),
    duration: float = 59.0,
    backlash_deg: float = 1.0,
    tau_min: float = 0.2,
    seed: int = 0,
    runs: bool = False,
) -> list:
    """``"ctc"`` without and with the internal preload (its play compensated and not) on a
    machine with ``backlash_deg`` of gear play: one dict per (speed, variant) with the
    loop's and the true pose errors, the wrist force, and the preload's smallest margin
    (``runs=True``: ``(row, run)`` pairs, for the figures)."""
    from rppm_opt.runtime.control.ctc import CTCController, PreloadSpec

    play = float(np.deg2rad(backlash_deg))
    plant = PlantParams(backlash_rad=play)
    variants = (("ctc", None), ("preload", PreloadSpec(tau_min)),
                ("preload+play", PreloadSpec(tau_min, play_rad=play)))  # fmt: skip
    out = []
    for speed in speeds:
        for label, pre in variants:
            t0 = time.perf_counter()
            run = run_case(CTCController(preload=pre), layout, speed, duration, plant, seed=seed)
            row = _row(label, layout, speed, duration, run, time.perf_counter() - t0)
            row["backlash_deg"] = float(backlash_deg)
            row["preload_min_margin_nm"] = run.summary.get("preload_min_margin_nm")
            out.append((row, run) if runs else row)
    return out


def wrist_force_errors(robot, log, wrench=None, internal=None, settle_s: float = 0.5) -> dict:
    """How far the cells' wrist forces are from those a hybrid law is asked for.

    The reference, the same for every law: at each logged FDS pose, the joint torques
    ``tau_ref = A^+ F + (I - A^+ A) tau_int`` (``F`` the desired platform wrench, constant
    ``wrench``; ``tau_int`` the requested internal force), the passive joints at zero, and
    the wrist forces that hold them, branch by branch from the torque map. The measured
    wrist forces are tared by the first logged row (the machine at rest, as the laws tare
    at activation). Rows after ``settle_s``.

    Returns:
        ``max_wrist_force_error_n`` (largest ``|f - f_ref|`` over wrists and rows),
        ``max_internal_error_nm`` (largest null-space part of ``tau_sensed - tau_ref``),
        ``max_wrench_error`` (``|A tau_sensed - F|`` per component).
    """
    n, nb = len(robot.actuated), len(robot.branches)
    F = np.zeros(3) if wrench is None else np.asarray(wrench, dtype=float)
    t_int = np.zeros(n) if internal is None else np.asarray(internal, dtype=float)
    t = log.column("t")
    pose = log.block("pose")
    f = log.block("f").reshape(log.rows, nb, 2)
    c0, s0 = np.cos(pose[0, 2]), np.sin(pose[0, 2])
    zero = f[0] @ np.array([[c0, -s0], [s0, c0]])  # platform frame at the first row
    cols = list(robot.actuated_columns)
    errs, ints, wr = [], [], []
    for k in np.flatnonzero(t >= settle_s):
        p = pose[k]
        c, s = np.cos(p[2]), np.sin(p[2])
        fk = f[k] - zero @ np.array([[c, s], [-s, c]])
        A = robot.wrench_matrix(p)
        pinv = A.T @ np.linalg.inv(A @ A.T)
        P = np.eye(n) - pinv @ A
        tau_ref = pinv @ F + P @ t_int
        M, _ = robot.functions.torque_map(p)
        full = np.zeros(2 * nb)
        full[cols] = tau_ref
        f_ref = np.linalg.solve(M, full).reshape(nb, 2)
        errs.append(np.max(np.hypot(*(fk - f_ref).T)))
        sensed = (M @ fk.ravel())[cols]
        ints.append(np.max(np.abs(P @ (sensed - tau_ref))))
        wr.append(np.abs(A @ sensed - F))
    return {
        "max_wrist_force_error_n": float(np.max(errs)) if errs else float("nan"),
        "max_internal_error_nm": float(np.max(ints)) if ints else float("nan"),
        "max_wrench_error": np.max(wr, axis=0).tolist() if wr else [],
    }


def _null_vector(robot, size_nm: float) -> np.ndarray:
    """The internal force at the start pose, scaled so its largest joint torque is
    ``size_nm`` (first nonzero component positive)."""
    A = robot.wrench_matrix(start_pose(robot))
    z = np.linalg.svd(A)[2][-1]
    z = z * np.sign(z[np.flatnonzero(np.abs(z) > 1e-9)[0]])
    return z / np.max(np.abs(z)) * size_nm


def internal_force_hold(
    layout: str = "6bar-1dor",
    trajectory: str = "thesis",
    duration: float = 59.0,
    internal_nm: float = 1.0,
    load=(10.0, 0.0, 0.2),
    speed: float = 1.0,
    seed: int = 0,
    runs: bool = False,
) -> list:
    """The thesis hybrid law, the PID and ``"hybrid-internal"`` holding (a) an internal force
    (the start pose's null vector, ``internal_nm`` at its largest joint) and (b) an external
    load ``load`` on the platform (the laws told to hold ``-load``), along ``trajectory``.
    One dict per (case, law) with the pose errors and :func:`wrist_force_errors`
    (``runs=True``: ``(row, run)`` pairs)."""
    from rppm_opt.models import RPPM
    from rppm_opt.runtime.control.hybrid import HybridController
    from rppm_opt.runtime.control.hybrid_internal import HybridInternalController

    robot = RPPM.preset(layout)
    z = _null_vector(robot, internal_nm)
    load = np.asarray(load, dtype=float)
    cases = (("internal", {"internal": z}, None, None, z),
             ("load", {"wrench": -load}, load, -load, None))  # fmt: skip
    out = []
    for case, ckw, ext, F, t_int in cases:
        laws = (("hybrid", HybridController(**ckw)),
                ("hybrid+ff", HybridController(feedforward="model", **ckw)),
                ("hybrid-internal", HybridInternalController(**ckw)),
                ("pid+ff", "pid"))  # fmt: skip
        for label, ctrl in laws:
            kw = {"external_wrench": ext} if ext is not None else {}
            t0 = time.perf_counter()
            run = run_case(ctrl, layout, speed, duration, seed=seed, trajectory=trajectory,
                           feedforward="model" if label == "pid+ff" else None, **kw)  # fmt: skip
            row = _row(label, layout, speed, duration, run, time.perf_counter() - t0)
            row["case"] = case
            row["trajectory"] = trajectory
            row.update(wrist_force_errors(robot, run.log_table, F, t_int))
            out.append((row, run) if runs else row)
    return out
