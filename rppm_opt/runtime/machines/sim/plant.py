"""The simulated RPPM: a MuJoCo model of the closed chain for any mechanism and layout.

Every present branch is a kinematic tree from its base: link 1 on the shoulder hinge
``s_j``, link 2 on the elbow hinge ``e_j``, all axes along z (the machine lies on a table,
so gravity is off). The platform is its own body on a planar joint (slides x, y and a hinge
phi about its centre); each branch is closed onto it by a ``connect`` equality at the wrist,
which leaves the wrist rotation free, so the passive wrists need no joint of their own. In
the 5-bar the "platform" is the common end point (slides x, y only) where both forearm tips
are connected. Joint angles are the thesis's: the shoulder from the global x axis, the elbow
relative to link 1; a body's zero pose has its link along its local x axis.

Wrist forces (what the load cells see) are the constraint forces of the wrist connects,
taken from ``efc_force``: the force that branch j exerts on the platform at its wrist,
global axes.

Actuated joints carry the motor and its gearhead. With gear backlash (``backlash_rad > 0``,
the default machine) the motor side is a body of its own: a hinge ``m_<joint>`` on the same
axis as the output joint, in the same parent body (the base for a shoulder, link 1 for an
elbow, which carries the elbow motor), whose angle is the rotor angle referred to the output
(rotor angle / N). It carries the rotor's inertia (N^2 J_m as its armature; for an elbow
drive the rotor-link coupling as well, :func:`_armature`), the gearhead's dry friction
(``frictionloss``) and viscous damping, and the motor torque ``eta N K_T I`` from
:class:`rppm_opt.models.drives.DCMotor` (current integrated exactly over each physics
step). The motor side drives the output through a dead zone of width
``backlash_rad``: a fixed tendon ``q_m - q`` with range ``[-b/2, b/2]`` is limited, so MuJoCo's
limit constraint acts only once the play is taken up and does nothing inside it. The
encoder sits on the motor side (:attr:`Plant.motor_angles`), as on the lab machine.

Why a tendon limit and not a spring-damper applied as a generalised force each step: the
limit is solved by MuJoCo's constraint solver together with the loop closures, implicitly,
so it is stable at the physics step for any stiffness (an explicit spring of a realistic
gear stiffness on the 0.02 kg m^2 reflected rotor needs ``k dt^2 / J`` well below 1 and
rings at every reversal), it needs no Python in the physics step, and its force is
exactly zero inside the dead zone. Its stiffness is set by ``gear_timeconst`` (MuJoCo
``solref``); with ``solimp`` 0.95-0.99 a 1 N m load compresses it by a few microradians.

With ``backlash_rad = 0`` the gear is rigid: no motor body, the rotor's inertia is the
output joint's armature (and, for an elbow drive, the coupling on links 1 and 2,
:func:`_armature`) and the gear friction acts on the output joint (the ideal machine,
:meth:`PlantParams.ideal`).

Passive joints (shoulders, elbows) have bearing friction; the passive wrists have no joint
(the connects leave their rotation free), so their friction acts on a fixed tendon measuring
the wrist's relative angle ``phi - (theta_s + theta_e)`` (6- and 8-bar).

``coupled=False`` builds the machine of the thesis's actuators-only experiment: each
actuated joint's motor and gearhead drive a bare output hub (``hub_inertia``), with no links
and no platform; the sensed joints still give a pose through the loop's FDS, the plant has
no true pose (NaN) and its cells read zero.

Masses and inertias come from :class:`rppm_opt.models.mass_params.MassParams`
(``PlantParams.mass``), the same parameters the model's dynamics uses
(``robot.dynamics(params.mass)``), so the model and the simulator can be held against each
other: link 1 carries the elbow drive's mass and housing inertia where the elbow is actuated
(one composite body). Friction comes from the same ``MassParams`` (``gear_coulomb``,
``gear_viscous`` per drive, ``bearing_coulomb``, ``bearing_viscous`` per revolute, wrists
included). The default machine's friction and backlash are calibrated against the thesis's
PID experiments (:meth:`MassParams.calibrated`, :data:`CALIBRATED`,
:mod:`rppm_opt.studies.lab.calibrate`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rppm_opt.errors import MassParamsError, PlantParameterError, require
from rppm_opt.models.drives import DCMotor
from rppm_opt.models.mass_params import (
    BEARINGS,
    CALIBRATED_FRICTION,
    DRIVES,
    Body,
    MassParams,
    composite,
)

mujoco = require("mujoco", "sim", "the simulated machine (rppm_opt.runtime.machines.sim)")

__all__ = [
    "CALIBRATED",
    "CALIBRATED_BACKLASH_RAD",
    "ConditionerFilter",
    "Plant",
    "PlantParams",
    "calibrated_mass",
    "conditioner_filter",
]

#: Full width of the calibrated machine's gear dead zone at the output, rad: the best of
#: rigid to the datasheet's 1 deg bound (1.75e-2 rad) on the PID run on the 6-bar, which
#: resolves it only weakly (rppm_opt.studies.lab.calibrate; docs/guide/simulated-machine.md).
#: 0: rigid gears, the encoders read the output.
CALIBRATED_BACKLASH_RAD = 0.0

#: The calibrated machine's four unstated parameters in one view: the friction of
#: :meth:`MassParams.calibrated` (its one source, with the sources of each value) and the
#: backlash above. gear_coulomb (N m), gear_viscous (N m s/rad): every drive at the output;
#: wrist_coulomb (N m): each passive wrist; backlash_rad (rad).
CALIBRATED = {**CALIBRATED_FRICTION, "backlash_rad": CALIBRATED_BACKLASH_RAD}


def calibrated_mass(
    gear_coulomb: float | None = None,
    gear_viscous: float | None = None,
    wrist_coulomb: float | None = None,
    passive_coulomb: float | None = None,
) -> MassParams:
    """:meth:`MassParams.calibrated` with other values of the calibrated friction (the
    calibration's candidates); None keeps the calibrated value.

    Args:
        gear_coulomb: Coulomb friction of every drive at the output, N m.
        gear_viscous: viscous friction of every drive at the output, N m s/rad.
        wrist_coulomb: Coulomb friction of each passive wrist, N m.
        passive_coulomb: Coulomb friction of each passive shoulder or elbow, N m.
    """
    return MassParams.calibrated(
        gear_coulomb=gear_coulomb, gear_viscous=gear_viscous, wrist_coulomb=wrist_coulomb,
        passive_coulomb=passive_coulomb,
    )  # fmt: skip


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters of the simulated machine (SI units).

    ``PlantParams()`` is the calibrated machine (the default everywhere);
    :meth:`PlantParams.ideal` is the rigid-gear, lightly damped machine the toolkit used
    before calibration (kept for tests against exact values).

    Attributes:
        motor: the DC motor on every actuated joint (its electrical constants). None: the
            motor of ``mass.motors`` with the gear ratio, efficiency and rotor inertia of
            ``mass``; a given motor must agree with ``mass`` on those three.
        mass: masses, inertias and friction (:class:`MassParams`): by default the thesis's
            masses with the calibrated friction (:meth:`MassParams.calibrated`).
        backlash_rad: full width of the gearheads' dead zone at the output, rad (0: rigid
            gears). The datasheet bounds it by 1 deg (1.75e-2 rad, thesis Chapter 2); the
            default, :data:`CALIBRATED_BACKLASH_RAD`, is the best of rigid to that bound on
            the PID run on the 6-bar, which resolves it only weakly.
        gear_timeconst: time constant of the gear contact once the play is taken up (MuJoCo
            ``solref`` of the backlash limit), s: a stiff gear, settled within a few ms.
        hub_inertia: output hub of a bare actuator (``coupled=False``), kg m^2: gearhead
            output shaft and coupling, an order-of-magnitude assumption.
        amplifier_limit_v: the amplifiers' output range, +-V (the motors' 12 V rating,
            docs/reference.md section 6).
        timestep: physics step, s.
        constraint_timeconst: stiffness of the loop-closure constraints (MuJoCo solref), s.
        rotor_coupling: the elbow drives' rotors at their true angular velocity, with the
            link they ride on (as the model, :mod:`rppm_opt.models.dynamics`); False: a
            reflected inertia alone (MuJoCo's plain armature), for comparison.
    """

    motor: DCMotor | None = None
    mass: MassParams = field(default_factory=MassParams.calibrated)
    backlash_rad: float = CALIBRATED_BACKLASH_RAD
    gear_timeconst: float = 2e-3
    hub_inertia: float = 1e-4
    amplifier_limit_v: float = 12.0
    timestep: float = 2.5e-4
    constraint_timeconst: float = 2e-3
    rotor_coupling: bool = True

    def __post_init__(self) -> None:
        if not (np.isfinite(self.backlash_rad) and self.backlash_rad >= 0.0):
            raise PlantParameterError(
                f"PlantParams.backlash_rad must be >= 0, got {self.backlash_rad!r}"
            )
        for name in ("gear_timeconst", "hub_inertia", "amplifier_limit_v", "timestep"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise PlantParameterError(f"PlantParams.{name} must be > 0, got {value!r}")
        m = self.mass
        if not isinstance(m, MassParams):
            raise MassParamsError(f"PlantParams.mass must be a MassParams, got {m!r}")
        for name in ("gear_ratio", "gear_efficiency", "rotor_inertia"):
            if np.ptp(getattr(m, name)) != 0.0:
                raise MassParamsError(
                    f"the simulator drives every joint with one motor: mass.{name} must be "
                    f"the same for every drive, got {getattr(m, name).tolist()}"
                )
        ratio, eff, rotor = m.gear_ratio[0], m.gear_efficiency[0], m.rotor_inertia[0]
        if self.motor is None:
            motor = DCMotor.named(
                m.motors[0], gear_ratio=ratio, gear_efficiency=eff, rotor_inertia=rotor
            )
            object.__setattr__(self, "motor", motor)
            return
        for name, value in (("gear_ratio", ratio), ("gear_efficiency", eff),
                            ("rotor_inertia", rotor)):  # fmt: skip
            if not np.isclose(getattr(self.motor, name), value, rtol=1e-12, atol=0.0):
                raise MassParamsError(
                    f"motor.{name} = {getattr(self.motor, name):g} disagrees with "
                    f"mass.{name} = {value:g}"
                )

    @classmethod
    def frictionless(cls, **kwargs) -> PlantParams:
        """The ideal machine (rigid gears) without friction in drives and bearings."""
        kwargs.setdefault("mass", MassParams.thesis().frictionless())
        kwargs.setdefault("backlash_rad", 0.0)
        return cls(**kwargs)

    @classmethod
    def ideal(cls, **kwargs) -> PlantParams:
        """The ideal machine: rigid gears and ``MassParams.thesis()``'s light friction
        (0.05 N m, 0.02 N m s/rad per drive, frictionless wrists): the simulator as it was
        before calibration. ``kwargs`` override fields."""
        kwargs.setdefault("mass", MassParams.thesis())
        kwargs.setdefault("backlash_rad", 0.0)
        return cls(**kwargs)

    @property
    def motor_side(self) -> bool:
        """True when the motor side is a body of its own (gear backlash present)."""
        return self.backlash_rad > 0.0


@dataclass(frozen=True)
class ConditionerFilter:
    """A load-cell conditioner's low-pass in discrete state space, one channel.

    ``x[k+1] = ad x[k] + bd u[k+1]`` and ``y[k+1] = c x[k+1]``: the continuous filter
    integrated exactly over one physics step for an input held constant across it (the
    wrist force of the step just taken). ``rest``: the state at rest at a unit input,
    ``-A^-1 B`` (DC gain 1, so ``c @ rest = 1``).

    Attributes:
        ad: (2, 2) state transition over one step.
        bd: (2, 1) input map over one step.
        c: (1, 2) output map.
        rest: (2, 1) rest state per unit input.
    """

    ad: np.ndarray
    bd: np.ndarray
    c: np.ndarray
    rest: np.ndarray


def conditioner_filter(cutoff_hz: float, dt: float) -> ConditionerFilter:
    """The conditioners' 2-pole Butterworth low-pass (-3 dB at ``cutoff_hz``, unit DC gain),
    as the data sheet gives it (docs/reference.md section 6: DC to 220 Hz), discretised by a
    zero-order hold over the physics step ``dt`` (exact for a piecewise-constant input).

    Its low-frequency group delay is ``sqrt(2) / (2 pi cutoff_hz)``, 1.02 ms at 220 Hz.
    """
    from scipy.linalg import expm, solve
    from scipy.signal import butter, tf2ss

    if not (np.isfinite(cutoff_hz) and cutoff_hz > 0.0):
        raise PlantParameterError(f"cutoff_hz must be > 0, got {cutoff_hz!r}")
    if not (np.isfinite(dt) and dt > 0.0):
        raise PlantParameterError(f"dt must be > 0, got {dt!r}")
    b, a = butter(2, 2.0 * np.pi * cutoff_hz, btype="low", analog=True)
    A, B, C, D = tf2ss(b, a)
    if np.any(D != 0.0):  # a strictly proper low-pass; the step below relies on it
        raise PlantParameterError(f"the conditioner filter must be strictly proper, D = {D!r}")
    # exact discretisation: expm of the augmented matrix [[A, B], [0, 0]] dt
    n = A.shape[0]
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n:] = A, B
    e = expm(aug * dt)
    return ConditionerFilter(e[:n, :n], e[:n, n:], np.asarray(C), -solve(A, B))


def _diag(i_z: float) -> str:
    """Diagonal inertia of a planar body with inertia ``i_z`` about z (and y)."""
    return f"{i_z / 10:.9g} {i_z:.9g} {i_z:.9g}"


def _inertial(body) -> str:
    cx, cy = body.com
    return (
        f'<inertial pos="{cx:.12g} {cy:.12g} 0" mass="{body.mass:.9g}" '
        f'diaginertia="{_diag(body.inertia)}"/>'
    )


def _rotor(name: str, params: PlantParams, pos: str) -> str:
    """Motor-side body of actuated joint ``name`` (with backlash): rotor hinge ``m_<name>``."""
    mp, k = params.mass, DRIVES.index(name)
    arm, fr, damp = _armature(params, name), mp.gear_coulomb[k], mp.gear_viscous[k]
    i_z = 1e-8 + _rotor_on_link(params, name)  # an elbow's rotor rides on link 1 (its N J_m)
    return (
        f'<body name="rotor_{name}" pos="{pos}">'
        f'<joint name="m_{name}" type="hinge" axis="0 0 1" '
        f'armature="{arm:.9g}" frictionloss="{fr:.9g}" damping="{damp:.9g}"/>'
        f'<inertial pos="0 0 0" mass="1e-3" diaginertia="{_diag(i_z)}"/></body>'
    )


def _rotor_on_link(params: PlantParams, name: str) -> float:
    """``N J_m`` for an elbow drive's rotor, 0 for a shoulder's (see :func:`_armature`)."""
    mp, k = params.mass, DRIVES.index(name)
    coupled = params.rotor_coupling and name[0] == "e"
    return float(mp.gear_ratio[k] * mp.rotor_inertia[k]) if coupled else 0.0


def _armature(params: PlantParams, name: str) -> float:
    """The armature of drive ``name``'s joint: the rotor at its true angular velocity.

    A shoulder drive's rotor sits on the base and turns at ``N qdot``: its energy is the
    reflected inertia ``N^2 J_m`` as MuJoCo's armature. An elbow drive's rotor rides on
    link 1 and turns at ``omega_1 + N qdot_e`` (the model's, :mod:`rppm_opt.models.dynamics`),
    which an armature alone misses (the rotor-link coupling ``N J_m omega_1 qdot_e``). With
    ``omega_2 = omega_1 + qdot_e`` the identity

        J_m (omega_1 + N qdot_e)^2
            = N J_m omega_2^2 - (N - 1) J_m omega_1^2 + N (N - 1) J_m qdot_e^2

    gives it exactly: ``N J_m`` on the body the joint turns (link 2, or the motor-side body
    with backlash), ``-(N - 1) J_m`` on link 1 and ``N (N - 1) J_m`` as the armature.
    Without ``params.rotor_coupling``: ``N^2 J_m`` for every drive.
    """
    mp, k = params.mass, DRIVES.index(name)
    if not _rotor_on_link(params, name):
        return mp.reflected_inertia(name)
    n, j_m = float(mp.gear_ratio[k]), float(mp.rotor_inertia[k])
    return n * (n - 1.0) * j_m


def _tendons(robot, params: PlantParams, coupled: bool) -> str:
    """Backlash dead zones (limited tendons q_m - q) and wrist friction (tendons)."""
    p = params
    out = []
    if p.motor_side:
        h = 0.5 * p.backlash_rad
        for name in robot.actuated:
            out.append(
                f'    <fixed name="play_{name}" limited="true" range="{-h:.9g} {h:.9g}" '
                f'solreflimit="{p.gear_timeconst:.9g} 1" solimplimit="0.95 0.99 0.001">'
                f'<joint joint="m_{name}" coef="1"/><joint joint="{name}" coef="-1"/></fixed>'
            )
    if coupled and robot.mechanism != "5bar":
        for j in robot.branches:
            k = BEARINGS.index(f"w{j}")
            fr, damp = p.mass.bearing_coulomb[k], p.mass.bearing_viscous[k]
            if fr == 0.0 and damp == 0.0:
                continue
            out.append(
                f'    <fixed name="wrist_{j}" frictionloss="{fr:.9g}" damping="{damp:.9g}">'
                f'<joint joint="pphi" coef="1"/><joint joint="s{j}" coef="-1"/>'
                f'<joint joint="e{j}" coef="-1"/></fixed>'
            )
    return "\n".join(out)


def build_xml(robot, params: PlantParams, coupled: bool = True) -> str:
    """MJCF text of the closed chain of ``robot`` (any mechanism and layout).

    ``coupled=False``: the actuators alone, each driving a bare hub (no links, no platform).
    """
    g = robot.geometry
    five_bar = robot.mechanism == "5bar"
    actuated = set(robot.actuated)
    p = params

    mp = p.mass

    def joint(name: str) -> str:
        if name in actuated and not p.motor_side:
            k = DRIVES.index(name)
            arm, fr, damp = _armature(p, name), mp.gear_coulomb[k], mp.gear_viscous[k]
        else:  # a passive joint, or the output bearing of a gearhead with play
            k = BEARINGS.index(name)
            arm, fr, damp = 0.0, mp.bearing_coulomb[k], mp.bearing_viscous[k]
        return (
            f'<joint name="{name}" type="hinge" axis="0 0 1" armature="{arm:.9g}" '
            f'frictionloss="{fr:.9g}" damping="{damp:.9g}"/>'
        )

    def rotor(name: str, pos: str) -> str:
        return _rotor(name, p, pos) if name in actuated and p.motor_side else ""

    tendons = _tendons(robot, p, coupled)
    tendon_xml = f"\n  <tendon>\n{tendons}\n  </tendon>" if tendons else ""
    option = (
        f'<option timestep="{p.timestep:.9g}" gravity="0 0 0" integrator="implicitfast" '
        f'cone="elliptic"/>'
    )
    if not coupled:
        hubs = []
        for k, name in enumerate(robot.actuated):
            ih = p.hub_inertia
            pos = f"{0.1 * k:.3g} 0 0"
            hubs.append(
                f"""
    <body name="hub_{name}" pos="{pos}">
      {joint(name)}
      <inertial pos="0 0 0" mass="0.05" diaginertia="{ih / 2:.9g} {ih / 2:.9g} {ih:.9g}"/>
    </body>
    {rotor(name, pos)}"""
            )
        return f"""<mujoco model="rppm_{robot.mechanism}_actuators">
  {option}
  <worldbody>{"".join(hubs)}
  </worldbody>{tendon_xml}
</mujoco>
"""

    bodies = []
    for j in robot.branches:
        a1, a2 = g.links[j - 1]
        bx, by = g.bases[j - 1]
        parts, parts2 = [mp.link_body(j, 1)], [mp.link_body(j, 2)]
        if f"e{j}" in actuated:  # the elbow drive rides on link 1, at the elbow axis
            parts.append(mp.drive_body(j, a1))
            # its rotor at its true rate (_armature): -(N - 1) J_m on link 1, and N J_m on
            # link 2 when the gear is rigid (with play, on the motor-side body)
            n_j_m = _rotor_on_link(p, f"e{j}")
            if n_j_m:
                j_m = float(mp.rotor_inertia[DRIVES.index(f"e{j}")])
                parts.append(Body(0.0, (a1, 0.0), j_m - n_j_m))
            if n_j_m and not p.motor_side:
                parts2.append(Body(0.0, (0.0, 0.0), n_j_m))
        b1, b2 = composite(parts), composite(parts2)
        bodies.append(
            f"""
    {rotor(f"s{j}", f"{bx:.12g} {by:.12g} 0")}
    <body name="link1_{j}" pos="{bx:.12g} {by:.12g} 0">
      {joint(f"s{j}")}
      {_inertial(b1)}
      <geom type="capsule" fromto="0 0 0 {a1:.12g} 0 0" size="0.008" contype="0" conaffinity="0"/>
      {rotor(f"e{j}", f"{a1:.12g} 0 0")}
      <body name="link2_{j}" pos="{a1:.12g} 0 0">
        {joint(f"e{j}")}
        {_inertial(b2)}
        <geom type="capsule" fromto="0 0 0 {a2:.12g} 0 0" size="0.006" contype="0" conaffinity="0"/>
        <site name="tip_{j}" pos="{a2:.12g} 0 0"/>
      </body>
    </body>"""
        )
    if five_bar:
        im = 1e-5
        plat = f"""
    <body name="platform" pos="0 0 0">
      <joint name="px" type="slide" axis="1 0 0"/>
      <joint name="py" type="slide" axis="0 1 0"/>
      <inertial pos="0 0 0" mass="{mp.end_point_mass:.9g}" diaginertia="{im} {im} {im}"/>
      <geom type="sphere" size="0.01" contype="0" conaffinity="0"/>"""
        for j in robot.branches:
            plat += f'\n      <site name="wrist_{j}" pos="0 0 0"/>'
    else:
        ip, (cx, cy) = mp.platform_inertia, mp.platform_com
        plat_inertial = (
            f'<inertial pos="{cx:.12g} {cy:.12g} 0" mass="{mp.platform_mass:.9g}" '
            f'diaginertia="{ip / 2:.9g} {ip / 2:.9g} {ip:.9g}"/>'
        )
        plat = f"""
    <body name="platform" pos="0 0 0">
      <joint name="px" type="slide" axis="1 0 0"/>
      <joint name="py" type="slide" axis="0 1 0"/>
      <joint name="pphi" type="hinge" axis="0 0 1"/>
      {plat_inertial}"""
        for j in robot.branches:
            ox, oy = g.wrist_offsets[j - 1]
            plat += f'\n      <site name="wrist_{j}" pos="{ox:.12g} {oy:.12g} 0"/>'
    plat += "\n    </body>"
    tc = p.constraint_timeconst
    eqs = "\n".join(
        f'    <connect name="close_{j}" site1="tip_{j}" site2="wrist_{j}" '
        f'solref="{tc:.9g} 1" solimp="0.99 0.999 0.001"/>'
        for j in robot.branches
    )
    return f"""<mujoco model="rppm_{robot.mechanism}">
  {option}
  <worldbody>{"".join(bodies)}{plat}
  </worldbody>
  <equality>
{eqs}
  </equality>{tendon_xml}
</mujoco>
"""


class Plant:
    """The MuJoCo closed chain plus the motors' electrical state; steps in physics time.

    Args:
        robot: the :class:`rppm_opt.RPPM` to simulate (mechanism, layout, geometry, modes).
        params: physical parameters.
        start: initial platform pose; every joint is set from ``robot.ik(start)``.
        coupled: False for the actuators alone (no links, no platform; see the module).
        cell_filter_hz: -3 dB frequency of the load-cell conditioners' 2-pole Butterworth
            low-pass, Hz (0: none); :attr:`sensed_wrist_forces` is the filtered force,
            integrated exactly per physics step (:func:`conditioner_filter`).
    """

    def __init__(
        self,
        robot,
        params: PlantParams,
        start,
        coupled: bool = True,
        cell_filter_hz: float = 0.0,
    ) -> None:
        self.robot = robot
        self.params = params
        self.coupled = coupled
        if not (np.isfinite(cell_filter_hz) and cell_filter_hz >= 0.0):
            raise PlantParameterError(f"cell_filter_hz must be >= 0, got {cell_filter_hz!r}")
        self.cell_filter_hz = float(cell_filter_hz)
        self._filter = (
            conditioner_filter(self.cell_filter_hz, params.timestep)
            if self.cell_filter_hz > 0.0
            else None
        )
        self.xml = build_xml(robot, params, coupled)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        names = [q for q in robot.joints if not q.startswith("w")]
        if not coupled:
            names = list(robot.actuated)
        self.joint_names = tuple(names)
        self._qadr = {q: int(m.jnt_qposadr[m.joint(q).id]) for q in names}
        self._dadr = {q: int(m.jnt_dofadr[m.joint(q).id]) for q in names}
        self._act_q = np.array([self._qadr[q] for q in robot.actuated])
        self._act_v = np.array([self._dadr[q] for q in robot.actuated])
        motor = [f"m_{q}" if params.motor_side else q for q in robot.actuated]
        self._mot_q = np.array([m.jnt_qposadr[m.joint(q).id] for q in motor])
        self._mot_v = np.array([m.jnt_dofadr[m.joint(q).id] for q in motor])
        platform = ("px", "py") if robot.mechanism == "5bar" else ("px", "py", "pphi")
        self._npose = len(platform)
        if coupled:
            self._plat_q = np.array([m.jnt_qposadr[m.joint(q).id] for q in platform])
            self._plat_v = np.array([m.jnt_dofadr[m.joint(q).id] for q in platform])
            self._eq_ids = np.array([m.equality(f"close_{j}").id for j in robot.branches])
        else:
            self._plat_q = self._plat_v = np.zeros(0, dtype=int)
            self._eq_ids = np.zeros(0, dtype=int)
        self.current = np.zeros(len(robot.actuated))
        self.volts = np.zeros(len(robot.actuated))
        self.amplifiers_on = False
        self.external_wrench = np.zeros(len(platform))
        self._wrist_forces = np.zeros((len(robot.branches), 2))
        self._sensed_forces = np.zeros((len(robot.branches), 2))
        # the conditioners' filter state, one 2-vector per channel (rows: the two states)
        self._filter_state = np.zeros((2, 2 * len(robot.branches)))
        self.reset(start)

    # -- state -------------------------------------------------------------------------
    def reset(self, start) -> None:
        """Put the machine at rest at pose ``start`` with zero current (play centred)."""
        mujoco.mj_resetData(self.model, self.data)
        q = self.robot.ik(start)
        for name, adr in self._qadr.items():
            self.data.qpos[adr] = q[name]
        self.data.qpos[self._mot_q] = self.data.qpos[self._act_q]
        if self.coupled:
            pose = np.array([start.x, start.y, start.phi])[: len(self._plat_q)]
            self.data.qpos[self._plat_q] = pose
        self.current[:] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self._rows = self._efc_rows()
        self._update_wrist_forces()
        self.settle_cells()

    def settle_cells(self) -> None:
        """Put the conditioners' filters at rest at the present wrist forces (their steady
        state: the sensed force equals the true one)."""
        self._sensed_forces[:] = self._wrist_forces
        if self._filter is not None:
            self._filter_state[:] = self._filter.rest @ self._wrist_forces.reshape(1, -1)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def joint_angles(self, names) -> np.ndarray:
        """True joint angles (rad) of ``names`` (shoulders and elbows, output side)."""
        return np.array([self.data.qpos[self._qadr[q]] for q in names])

    @property
    def actuated_angles(self) -> np.ndarray:
        """True output-side angles of the actuated joints, rad."""
        return self.data.qpos[self._act_q].copy()

    @property
    def actuated_rates(self) -> np.ndarray:
        return self.data.qvel[self._act_v].copy()

    @property
    def motor_angles(self) -> np.ndarray:
        """Motor-side angles referred to the output (rotor angle / N), rad: what the
        encoders see. Equal to :attr:`actuated_angles` with a rigid gear."""
        return self.data.qpos[self._mot_q].copy()

    @property
    def motor_rates(self) -> np.ndarray:
        """Motor-side rates referred to the output, rad/s (the back-EMF's speed / N)."""
        return self.data.qvel[self._mot_v].copy()

    @property
    def pose(self) -> np.ndarray:
        """True platform pose (x, y, phi); (x, y) in the 5-bar; NaN for bare actuators."""
        if not self.coupled:
            return np.full(self._npose, np.nan)
        return self.data.qpos[self._plat_q].copy()

    @property
    def wrist_forces(self) -> np.ndarray:
        """(nb, 2) force each branch exerts on the platform at its wrist, global axes."""
        return self._wrist_forces.copy()

    @property
    def sensed_wrist_forces(self) -> np.ndarray:
        """:attr:`wrist_forces` through the conditioners' Butterworth filters
        (``cell_filter_hz``; the true force when there is none)."""
        return self._sensed_forces.copy()

    @property
    def motor_torques(self) -> np.ndarray:
        return self.params.motor.output_torque(self.current)

    def _efc_rows(self) -> np.ndarray:
        """efc rows (x, y) of each wrist connect: equality rows come first, 3 per connect."""
        d = self.data
        rows = np.zeros((len(self._eq_ids), 2), dtype=int)
        eq_type = mujoco.mjtConstraint.mjCNSTR_EQUALITY
        for k, eq in enumerate(self._eq_ids):
            found = np.nonzero((d.efc_type[: d.nefc] == eq_type) & (d.efc_id[: d.nefc] == eq))[0]
            rows[k] = found[:2]
        return rows

    def _update_wrist_forces(self) -> None:
        # efc_force acts +on body1 (the branch tip) and -on body2 (the platform).
        if self.coupled:
            np.negative(self.data.efc_force[self._rows], out=self._wrist_forces)

    # -- time --------------------------------------------------------------------------
    def advance(self, duration: float) -> None:
        """Integrate the machine for ``duration`` s at the latched voltages."""
        m, d, motor = self.model, self.data, self.params.motor
        steps = max(1, round(duration / m.opt.timestep))
        dt = m.opt.timestep
        filt, state = self._filter, self._filter_state
        u = self._wrist_forces.reshape(1, -1)  # a view: follows each step's forces
        sensed = self._sensed_forces.reshape(1, -1)
        lim = self.params.amplifier_limit_v
        volts = np.clip(self.volts, -lim, lim)
        for _ in range(steps):
            qdot = d.qvel[self._mot_v]
            if self.amplifiers_on:
                self.current[:] = motor.step_current(self.current, volts, qdot, dt)
            else:
                self.current[:] = 0.0  # amplifier off: open circuit, no current
            d.qfrc_applied[:] = 0.0
            d.qfrc_applied[self._mot_v] = motor.output_torque(self.current)
            if self.coupled:
                d.qfrc_applied[self._plat_v] += self.external_wrench
            mujoco.mj_step(m, d)
            self._update_wrist_forces()
            if filt is None:
                self._sensed_forces[:] = self._wrist_forces
                continue
            # the filter's exact step for a force held constant across it (zero-order hold)
            state[:] = filt.ad @ state + filt.bd @ u
            np.matmul(filt.c, state, out=sensed)
