"""Mass parameters of the RPPM's moving parts: masses, inertias and friction, in SI units.

:class:`MassParams` holds, per branch, per drive (:data:`DRIVES`) and per bearing
(:data:`BEARINGS`), the links' masses, centres of mass and inertias, the platform and the
5-bar's end point, the elbow drives' housings, the rotors and gearheads and the drives' and
bearings' Coulomb and viscous friction; it validates every value on construction (a
:class:`~rppm_opt.errors.MassParamsError` names the field and the entry at fault).
:meth:`MassParams.thesis` gives the lab machine's values with their sources and
:meth:`MassParams.calibrated` the friction the simulator was calibrated to
(:data:`CALIBRATED_FRICTION`); :class:`Body` and :func:`composite` are the planar rigid
bodies the dynamics sums. The drive constants (gear ratio, rotor inertia, gear efficiency)
come from :mod:`rppm_opt.models.drives`; :class:`~rppm_opt.models.dynamics.Dynamics` turns
these parameters into M(x), h(x, xdot) and the friction terms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from rppm_opt.errors import MassParamsError
from rppm_opt.models.drives import GEAR_EFFICIENCY, GEAR_RATIO, MOTORS, ROTOR_INERTIA
from rppm_opt.models.geometry import Geometry

__all__ = [
    "BEARINGS",
    "CALIBRATED_FRICTION",
    "DRIVES",
    "Body",
    "MassParams",
    "composite",
]

#: Joints that may carry a drive (motor + gearhead), the order of per-drive arrays.
DRIVES = ("s1", "e1", "s2", "e2", "s3", "e3")


#: Every revolute of the three branches, the order of per-bearing arrays.
BEARINGS = ("s1", "e1", "w1", "s2", "e2", "w2", "s3", "e3", "w3")


#: The friction :meth:`MassParams.calibrated` gives the lab machine (sources and procedure
#: there and in docs/guide/simulated-machine.md): per drive at the output, Coulomb N m and
#: viscous N m s/rad (fitted to the actuators-only PID run); per passive wrist and per
#: passive shoulder or elbow, Coulomb N m (fitted to the 6-bar PID run). The hybrid run is
#: fitted to nothing. Every candidate of the search and its cost:
#: benchmarks/calibration/search.md (``python benchmarks/calibrate_machine.py``).
CALIBRATED_FRICTION = {
    "gear_coulomb": 1.0,
    "gear_viscous": 0.5,
    "wrist_coulomb": 0.3,
    "passive_coulomb": 0.005,
}


class Body:
    """A planar rigid body: mass, centre of mass (local frame) and inertia about it (z)."""

    __slots__ = ("com", "inertia", "mass")

    def __init__(self, mass: float, com, inertia: float) -> None:
        self.mass = float(mass)
        self.com = np.asarray(com, dtype=float).reshape(2)
        self.inertia = float(inertia)

    def __repr__(self) -> str:
        return f"Body(mass={self.mass:g}, com={self.com.tolist()}, inertia={self.inertia:g})"


def composite(bodies) -> Body:
    """The single rigid body of several bodies fixed together (parallel-axis theorem)."""
    bodies = list(bodies)
    m = sum(b.mass for b in bodies)
    if m <= 0.0:
        return Body(0.0, (0.0, 0.0), sum(b.inertia for b in bodies))
    c = sum(b.mass * b.com for b in bodies) / m
    i = sum(b.inertia + b.mass * float(np.sum((b.com - c) ** 2)) for b in bodies)
    return Body(m, c, i)


def _array(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise MassParamsError(f"{name} must be numeric, got {value!r}") from None
    if arr.shape != shape:
        try:
            arr = np.broadcast_to(arr, shape).copy()
        except ValueError:
            raise MassParamsError(
                f"{name} must have shape {shape} (or broadcast to it), got {arr.shape}"
            ) from None
    if not np.all(np.isfinite(arr)):
        raise MassParamsError(f"{name} has non-finite entries: {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def _labels(shape: tuple[int, ...], names) -> list[str]:
    if names is None:
        return [str(i) for i in np.ndindex(shape)]
    return list(names)


def _require(name: str, arr: np.ndarray, ok: np.ndarray, what: str, names=None) -> None:
    if np.all(ok):
        return
    labels = _labels(arr.shape, names)
    bad = [
        f"{labels[k]} = {v:g}"
        for k, (v, good) in enumerate(zip(arr.ravel(), ok.ravel(), strict=True))
        if not good
    ]
    raise MassParamsError(f"{name} must be {what}: " + ", ".join(bad))


def _identity(params) -> tuple:
    """Every field of a :class:`MassParams` as hashable values (arrays as tuples)."""
    out = []
    for f in fields(params):
        v = getattr(params, f.name)
        out.append(tuple(np.ravel(v).tolist()) if isinstance(v, np.ndarray) else v)
    return tuple(out)


_LINKS = [f"branch {j} link {k}" for j in (1, 2, 3) for k in (1, 2)]


@dataclass(frozen=True, eq=False)
class MassParams:
    """Mass, inertia and friction of the RPPM's moving parts (SI units, planar: inertia about z).

    Per-branch arrays are indexed by branch (1, 2, 3 -> rows 0, 1, 2); per-drive arrays follow
    :data:`DRIVES` (s1, e1, s2, e2, s3, e3) and apply where that joint is actuated; per-bearing
    arrays follow :data:`BEARINGS` (s1, e1, w1, ...) and apply where that joint is passive.
    Scalars broadcast. :meth:`thesis` gives the lab machine's values and their sources.

    Attributes:
        link_mass: (3, 2) mass of link 1 and link 2 of each branch, kg.
        link_com: (3, 2, 2) centre of mass of each link in its own frame (x along the link
            from its proximal joint), m.
        link_inertia: (3, 2) inertia of each link about its centre of mass, kg m^2.
        platform_mass: the platform with its load cells and slides, kg.
        platform_com: its centre of mass in the platform frame, from the platform centre, m.
        platform_inertia: about its centre of mass, kg m^2.
        end_point_mass: the 5-bar's end point (joint hardware lumped as a point mass), kg.
        drive_mass: (6,) motor + gearhead + encoder of each drive, kg. An elbow drive rides on
            link 1 of its branch, its centre at the elbow axis; a shoulder drive sits on the
            base and adds no moving mass.
        drive_inertia: (6,) inertia of an elbow drive's housing about its own axis, kg m^2.
        motors: (6,) motor variant of each drive, ``"regular"`` or ``"supra"`` (labels).
        rotor_inertia: (6,) rotor inertia at the motor shaft, kg m^2.
        gear_ratio: (6,) gearhead ratio N (motor turns per output turn).
        gear_efficiency: (6,) fraction of the motor torque delivered at the output, (0, 1].
        gear_coulomb: (6,) Coulomb friction of each drive at the output shaft, N m.
        gear_viscous: (6,) viscous friction of each drive at the output shaft, N m s/rad.
        bearing_coulomb: (9,) Coulomb friction of each passive revolute, N m.
        bearing_viscous: (9,) viscous friction of each passive revolute, N m s/rad.
        coulomb_velocity: joint rate at which the model's smooth Coulomb term
            ``tanh(qdot / v_c)`` reaches 76 % of its value, rad/s.
    """

    link_mass: Any = 0.08
    link_com: Any = ((0.1, 0.0), (0.1, 0.0))
    link_inertia: Any = 2.708e-4
    platform_mass: float = 0.35
    platform_com: Any = (0.0, 0.0)
    platform_inertia: float = 1.5e-3
    end_point_mass: float = 0.10
    drive_mass: Any = 0.40
    drive_inertia: Any = 6.1e-5
    motors: Any = "regular"
    rotor_inertia: Any = ROTOR_INERTIA["regular"]
    gear_ratio: Any = GEAR_RATIO
    gear_efficiency: Any = GEAR_EFFICIENCY
    gear_coulomb: Any = 0.05
    gear_viscous: Any = 0.02
    bearing_coulomb: Any = 0.005
    bearing_viscous: Any = 0.002
    coulomb_velocity: float = 0.01

    def __post_init__(self) -> None:
        def put(name, value):
            object.__setattr__(self, name, value)

        put("link_mass", _array("link_mass", self.link_mass, (3, 2)))
        put("link_com", _array("link_com", self.link_com, (3, 2, 2)))
        put("link_inertia", _array("link_inertia", self.link_inertia, (3, 2)))
        put("platform_com", _array("platform_com", self.platform_com, (2,)))
        for name in ("platform_mass", "platform_inertia", "end_point_mass", "coulomb_velocity"):
            v = getattr(self, name)
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise MassParamsError(f"{name} must be a number, got {v!r}") from None
            if not math.isfinite(v):
                raise MassParamsError(f"{name} must be finite, got {v}")
            put(name, v)
        for name in ("drive_mass", "drive_inertia", "rotor_inertia", "gear_ratio",
                     "gear_efficiency", "gear_coulomb", "gear_viscous"):  # fmt: skip
            put(name, _array(name, getattr(self, name), (6,)))
        for name in ("bearing_coulomb", "bearing_viscous"):
            put(name, _array(name, getattr(self, name), (9,)))
        motors = (self.motors,) * 6 if isinstance(self.motors, str) else tuple(self.motors)
        if len(motors) != 6 or any(m not in MOTORS for m in motors):
            raise MassParamsError(
                f"motors must be 'regular' or 'supra' for each of {DRIVES}, got {self.motors!r}"
            )
        put("motors", motors)
        self._validate()

    def _validate(self) -> None:
        _require("link_mass", self.link_mass, self.link_mass > 0, "positive (kg)", _LINKS)
        _require(
            "link_inertia", self.link_inertia, self.link_inertia > 0,
            "positive (kg m^2; a planar inertia is positive definite only if > 0)", _LINKS,
        )  # fmt: skip
        if not self.platform_mass > 0:
            raise MassParamsError(f"platform_mass must be positive, got {self.platform_mass:g} kg")
        if not self.platform_inertia > 0:
            raise MassParamsError(
                f"platform_inertia must be positive (positive definite), got "
                f"{self.platform_inertia:g} kg m^2"
            )
        if not self.end_point_mass > 0:
            raise MassParamsError(
                f"end_point_mass must be positive, got {self.end_point_mass:g} kg"
            )
        if not self.coulomb_velocity > 0:
            raise MassParamsError(
                f"coulomb_velocity must be positive, got {self.coulomb_velocity:g} rad/s"
            )
        for name, what in (
            ("drive_mass", "non-negative (kg)"),
            ("drive_inertia", "non-negative (kg m^2)"),
            ("rotor_inertia", "non-negative (kg m^2)"),
            ("gear_coulomb", "non-negative (N m)"),
            ("gear_viscous", "non-negative (N m s/rad)"),
        ):
            a = getattr(self, name)
            _require(name, a, a >= 0, what, DRIVES)
        _require("gear_ratio", self.gear_ratio, self.gear_ratio > 0, "positive", DRIVES)
        e = self.gear_efficiency
        _require("gear_efficiency", e, (e > 0) & (e <= 1), "in (0, 1]", DRIVES)
        for name in ("bearing_coulomb", "bearing_viscous"):
            a = getattr(self, name)
            _require(name, a, a >= 0, "non-negative", BEARINGS)

    # -- construction ------------------------------------------------------------------
    @classmethod
    def thesis(cls, geometry: Geometry | None = None, motors="regular", **overrides) -> MassParams:
        """The lab machine's values (SI units) and where each comes from.

        - Links: aluminium bars 25 x 6 mm, as long as the geometry's links (0.2 m):
          2700 kg/m^3 x 0.025 x 0.006 x 0.2 = 0.081 kg, taken as 0.08 kg; centre of mass at
          mid-length; inertia of a bar ``m (l^2 + w^2) / 12``. docs/reference.md section 8
          (aluminium links with lightening holes) and the simulator's former
          values; the bar section is an assumption (the thesis gives no link masses).
        - Elbow drive (motor + 134:1 gearhead + encoder): 0.40 kg at the elbow axis, its
          housing a 35 mm cylinder, ``m r^2 / 2`` = 6.1e-5 kg m^2. The thesis says each first
          link carries the elbow motor; the mass is an assumption of the order of the
          3557 + gearhead catalogue weights.
        - Platform with six load cells on crossed-roller slides: 0.35 kg, 1.5e-3 kg m^2 about
          its centre (assumption, the simulator's former value). 5-bar end point: 0.10 kg.
        - Rotors: :data:`~rppm_opt.models.drives.ROTOR_INERTIA` (about 10 g cm^2 in the
          thesis's datasheet); gearhead :data:`~rppm_opt.models.drives.GEAR_RATIO`, 134:1
          (thesis Chapter 2).
        - Gear efficiency :data:`~rppm_opt.models.drives.GEAR_EFFICIENCY`, 0.8: the
          simulator's former value, between the datasheet's motor efficiency (75-78 %) and
          above typical planetary heads (60-70 %); to be calibrated.
        - Friction: the ideal machine's light placeholder, not the lab's (that is
          :meth:`calibrated`): drives 0.05 N m Coulomb and 0.02 N m s/rad viscous at the
          output, passive shoulders and elbows 0.005 N m and 0.002 N m s/rad, wrists
          frictionless; the simulator's former values, well below the datasheet's motor
          friction (0.27-0.54 N m at the output through 134:1, docs/reference.md section 8).

        Args:
            geometry: link lengths for the links' centres and inertias (thesis geometry).
            motors: ``"regular"``, ``"supra"`` or one per drive (:data:`DRIVES`); sets
                ``rotor_inertia`` from :data:`~rppm_opt.models.drives.ROTOR_INERTIA`.
            overrides: any field, replacing the value above.
        """
        g = geometry if geometry is not None else Geometry.thesis()
        lengths = np.asarray(g.links, dtype=float)
        width = 0.025
        mass = 0.08
        kinds = (motors,) * 6 if isinstance(motors, str) else tuple(motors)
        try:
            rotor = [ROTOR_INERTIA[k] for k in kinds]
        except (KeyError, TypeError):
            raise MassParamsError(f"motors must be 'regular' or 'supra', got {motors!r}") from None
        wrist = np.array([b.startswith("w") for b in BEARINGS])
        values = dict(
            link_mass=np.full((3, 2), mass),
            link_com=np.stack([0.5 * lengths, np.zeros((3, 2))], axis=-1),
            link_inertia=mass * (lengths**2 + width**2) / 12.0,
            platform_mass=0.35,
            platform_com=(0.0, 0.0),
            platform_inertia=1.5e-3,
            end_point_mass=0.10,
            drive_mass=0.40,
            drive_inertia=0.5 * 0.40 * 0.0175**2,
            motors=kinds,
            rotor_inertia=rotor,
            gear_ratio=GEAR_RATIO,
            gear_efficiency=GEAR_EFFICIENCY,
            gear_coulomb=0.05,
            gear_viscous=0.02,
            bearing_coulomb=np.where(wrist, 0.0, 0.005),
            bearing_viscous=np.where(wrist, 0.0, 0.002),
            coulomb_velocity=0.01,
        )
        unknown = set(overrides) - {f.name for f in fields(cls)}
        if unknown:
            raise MassParamsError(f"unknown MassParams field(s): {sorted(unknown)}")
        values.update(overrides)
        return cls(**values)

    @classmethod
    def calibrated(
        cls,
        geometry: Geometry | None = None,
        motors="regular",
        *,
        gear_coulomb: float | None = None,
        gear_viscous: float | None = None,
        wrist_coulomb: float | None = None,
        passive_coulomb: float | None = None,
        **overrides,
    ) -> MassParams:
        """The lab machine as the simulator reproduces it: :meth:`thesis`'s masses with the
        friction of :data:`CALIBRATED_FRICTION`, found against the thesis's PID experiments.

        This is the one source of the calibrated friction: ``rppm_opt.runtime.machines.sim.plant``'s
        ``CALIBRATED`` and the default simulated machine read it from here.

        - Drives (motor and gearhead referred to the output): Coulomb ``gear_coulomb``
          (N m) and viscous ``gear_viscous`` (N m s/rad), fitted to the actuators-only PID
          run (thesis 3.5.3: max joint error ~0.02 rad at ~34 s, max voltage ~4.4 V at ~8 s,
          FDS of the sensed joints ~3 mm and ~0.025 rad at ~34 s). The datasheet's motor
          friction alone is 0.27-0.54 N m at the output (docs/reference.md section 8); the rest is
          the planetary head's loss, which the datasheet does not give.
        - Passive wrists: ``wrist_coulomb`` (N m) each, fitted to the PID run on the 6-bar
          (searched 0-0.5 N m; below 0.1 N m that run's wrist force and orientation error
          halve). Far above a ball bearing's ~1e-3 N m: the wrists also carry the load
          cells' cables (docs/reference.md section 6), the likely source of the drag.
        - Passive shoulders and elbows: ``passive_coulomb`` (N m), a plain bearing; on the
          same run a passive s1 that drags like an unpowered drive (0.3 or 1 N m) fits
          worse. Viscous terms: :meth:`thesis`'s bearing value, the wrists included.

        The procedure is :func:`rppm_opt.studies.lab.calibrate.calibrate`; the backlash, the other
        calibrated quantity, belongs to the simulated gear
        (``rppm_opt.runtime.machines.sim.plant.PlantParams.backlash_rad``).

        Args:
            geometry, motors: as :meth:`thesis`.
            gear_coulomb, gear_viscous, wrist_coulomb, passive_coulomb: other values of the
                calibrated quantities (the calibration's candidates); None: the calibrated
                value.
            overrides: any field, replacing the calibrated or thesis value.
        """
        c = dict(CALIBRATED_FRICTION)
        given = {"gear_coulomb": gear_coulomb, "gear_viscous": gear_viscous,
                 "wrist_coulomb": wrist_coulomb, "passive_coulomb": passive_coulomb}  # fmt: skip
        c.update({k: v for k, v in given.items() if v is not None})
        base = cls.thesis(geometry, motors)
        wrist = np.array([b.startswith("w") for b in BEARINGS])
        shoulder = BEARINGS.index("s1")
        values = dict(
            gear_coulomb=c["gear_coulomb"],
            gear_viscous=c["gear_viscous"],
            bearing_coulomb=np.where(wrist, c["wrist_coulomb"], c["passive_coulomb"]),
            bearing_viscous=np.where(wrist, base.bearing_viscous[shoulder], base.bearing_viscous),
        )
        values.update(overrides)
        return base.replace(**values)

    def replace(self, **changes) -> MassParams:
        """A copy with some fields changed (validated again)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        unknown = set(changes) - set(values)
        if unknown:
            raise MassParamsError(f"unknown MassParams field(s): {sorted(unknown)}")
        values.update(changes)
        return MassParams(**values)

    def frictionless(self) -> MassParams:
        """The same masses with every friction term zero."""
        return self.replace(gear_coulomb=0.0, gear_viscous=0.0, bearing_coulomb=0.0,
                            bearing_viscous=0.0)  # fmt: skip

    # -- derived -----------------------------------------------------------------------
    def reflected_inertia(self, joint: str) -> float:
        """``N^2 J_m`` of the drive at ``joint`` (s1 ... e3), kg m^2 at the output shaft."""
        k = DRIVES.index(joint)
        return float(self.gear_ratio[k] ** 2 * self.rotor_inertia[k])

    def link_body(self, branch: int, link: int) -> Body:
        """Link ``link`` (1 or 2) of ``branch`` alone, in its own frame."""
        j, k = branch - 1, link - 1
        return Body(self.link_mass[j, k], self.link_com[j, k], self.link_inertia[j, k])

    def drive_body(self, branch: int, link1_length: float) -> Body:
        """The elbow drive of ``branch`` in link 1's frame (at the elbow axis)."""
        k = DRIVES.index(f"e{branch}")
        return Body(self.drive_mass[k], (link1_length, 0.0), self.drive_inertia[k])

    # -- identity ----------------------------------------------------------------------
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MassParams):
            return NotImplemented
        return _identity(self) == _identity(other)

    def __hash__(self) -> int:
        return hash(_identity(self))

    def __repr__(self) -> str:
        return (
            f"MassParams(links={self.link_mass.ravel().tolist()} kg, platform="
            f"{self.platform_mass:g} kg, drives={self.drive_mass.tolist()} kg, motors="
            f"{self.motors[0] if len(set(self.motors)) == 1 else self.motors})"
        )
