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

Actuated joints carry the motor: reflected rotor inertia N^2 J_m as the joint's armature,
gear friction as dry friction (``frictionloss``) plus viscous damping, and the motor's
torque applied as a generalised force from the DC-motor model of
:class:`rppm_opt.runtime.motor.DCMotor` (current integrated exactly over each physics step).
Passive joints are free apart from bearing friction.

Masses, inertias and friction come from :class:`rppm_opt.models.dynamics.MassParams`
(``PlantParams.mass``), the same parameters the model's dynamics uses
(``robot.dynamics(params.mass)``), so the model and the simulator can be held against each
other: link 1 carries the elbow drive's mass and housing inertia where the elbow is actuated
(one composite body), each actuated joint has the drive's reflected rotor inertia
``N^2 J_m`` as armature and its gear friction, each passive shoulder or elbow its bearing
friction. The wrists (connect equalities) have no bearing friction in the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from rppm_opt.errors import MassParamsError
from rppm_opt.models.dynamics import BEARINGS, DRIVES, MassParams, composite
from rppm_opt.runtime.motor import DCMotor

__all__ = ["Plant", "PlantParams"]


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters of the simulated machine (SI units).

    Attributes:
        motor: the DC motor on every actuated joint (its electrical constants). None: the
            motor of ``mass.motors`` with the gear ratio, efficiency and rotor inertia of
            ``mass``; a given motor must agree with ``mass`` on those three.
        mass: masses, inertias and friction (:class:`MassParams`, thesis values).
        timestep: physics step, s.
        constraint_timeconst: stiffness of the loop-closure constraints (MuJoCo solref), s.
    """

    motor: DCMotor | None = None
    mass: MassParams = field(default_factory=MassParams.thesis)
    timestep: float = 2.5e-4
    constraint_timeconst: float = 2e-3

    def __post_init__(self) -> None:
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
        """The default machine without friction in drives and bearings."""
        kwargs.setdefault("mass", MassParams.thesis().frictionless())
        return cls(**kwargs)


def _diag(i_z: float) -> str:
    """Diagonal inertia of a planar body with inertia ``i_z`` about z (and y)."""
    return f"{i_z / 10:.9g} {i_z:.9g} {i_z:.9g}"


def _inertial(body) -> str:
    cx, cy = body.com
    return (
        f'<inertial pos="{cx:.12g} {cy:.12g} 0" mass="{body.mass:.9g}" '
        f'diaginertia="{_diag(body.inertia)}"/>'
    )


def build_xml(robot, params: PlantParams) -> str:
    """MJCF text of the closed chain of ``robot`` (any mechanism and layout)."""
    g = robot.geometry
    five_bar = robot.mechanism == "5bar"
    actuated = set(robot.actuated)
    p = params

    mp = p.mass

    def joint(name: str) -> str:
        if name in actuated:
            k = DRIVES.index(name)
            arm, fr, damp = mp.reflected_inertia(name), mp.gear_coulomb[k], mp.gear_viscous[k]
        else:
            k = BEARINGS.index(name)
            arm, fr, damp = 0.0, mp.bearing_coulomb[k], mp.bearing_viscous[k]
        return (
            f'<joint name="{name}" type="hinge" axis="0 0 1" armature="{arm:.9g}" '
            f'frictionloss="{fr:.9g}" damping="{damp:.9g}"/>'
        )

    bodies = []
    for j in robot.branches:
        a1, a2 = g.links[j - 1]
        bx, by = g.bases[j - 1]
        parts = [mp.link_body(j, 1)]
        if f"e{j}" in actuated:  # the elbow drive rides on link 1, at the elbow axis
            parts.append(mp.drive_body(j, a1))
        b1, b2 = composite(parts), mp.link_body(j, 2)
        bodies.append(
            f"""
    <body name="link1_{j}" pos="{bx:.12g} {by:.12g} 0">
      {joint(f"s{j}")}
      {_inertial(b1)}
      <geom type="capsule" fromto="0 0 0 {a1:.12g} 0 0" size="0.008" contype="0" conaffinity="0"/>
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
  <option timestep="{p.timestep:.9g}" gravity="0 0 0" integrator="implicitfast" cone="elliptic"/>
  <worldbody>{"".join(bodies)}{plat}
  </worldbody>
  <equality>
{eqs}
  </equality>
</mujoco>
"""


class Plant:
    """The MuJoCo closed chain plus the motors' electrical state; steps in physics time.

    Args:
        robot: the :class:`rppm_opt.RPPM` to simulate (mechanism, layout, geometry, modes).
        params: physical parameters.
        start: initial platform pose; every joint is set from ``robot.ik(start)``.
    """

    def __init__(self, robot, params: PlantParams, start) -> None:
        self.robot = robot
        self.params = params
        self.xml = build_xml(robot, params)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.joint_names = tuple(robot.joints)
        names = [q for q in self.joint_names if not q.startswith("w")]
        self._qadr = {q: int(m.jnt_qposadr[m.joint(q).id]) for q in names}
        self._dadr = {q: int(m.jnt_dofadr[m.joint(q).id]) for q in names}
        self._act_q = np.array([self._qadr[q] for q in robot.actuated])
        self._act_v = np.array([self._dadr[q] for q in robot.actuated])
        platform = ("px", "py") if robot.mechanism == "5bar" else ("px", "py", "pphi")
        self._plat_q = np.array([m.jnt_qposadr[m.joint(q).id] for q in platform])
        self._plat_v = np.array([m.jnt_dofadr[m.joint(q).id] for q in platform])
        self._eq_ids = np.array([m.equality(f"close_{j}").id for j in robot.branches])
        self.current = np.zeros(len(robot.actuated))
        self.volts = np.zeros(len(robot.actuated))
        self.amplifiers_on = False
        self.external_wrench = np.zeros(len(platform))
        self._wrist_forces = np.zeros((len(robot.branches), 2))
        self.reset(start)

    # -- state -------------------------------------------------------------------------
    def reset(self, start) -> None:
        """Put the machine at rest at pose ``start`` with zero current."""
        mujoco.mj_resetData(self.model, self.data)
        q = self.robot.ik(start)
        for name, adr in self._qadr.items():
            self.data.qpos[adr] = q[name]
        pose = np.array([start.x, start.y, start.phi])[: len(self._plat_q)]
        self.data.qpos[self._plat_q] = pose
        self.current[:] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self._rows = self._efc_rows()
        self._update_wrist_forces()

    @property
    def time(self) -> float:
        return float(self.data.time)

    def joint_angles(self, names) -> np.ndarray:
        """True joint angles (rad) of ``names`` (shoulders and elbows)."""
        return np.array([self.data.qpos[self._qadr[q]] for q in names])

    @property
    def actuated_angles(self) -> np.ndarray:
        return self.data.qpos[self._act_q].copy()

    @property
    def actuated_rates(self) -> np.ndarray:
        return self.data.qvel[self._act_v].copy()

    @property
    def pose(self) -> np.ndarray:
        """True platform pose (x, y, phi); (x, y) in the 5-bar."""
        return self.data.qpos[self._plat_q].copy()

    @property
    def wrist_forces(self) -> np.ndarray:
        """(nb, 2) force each branch exerts on the platform at its wrist, global axes."""
        return self._wrist_forces.copy()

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
        np.negative(self.data.efc_force[self._rows], out=self._wrist_forces)

    # -- time --------------------------------------------------------------------------
    def advance(self, duration: float) -> None:
        """Integrate the machine for ``duration`` s at the latched voltages."""
        m, d, motor = self.model, self.data, self.params.motor
        steps = max(1, round(duration / m.opt.timestep))
        dt = m.opt.timestep
        for _ in range(steps):
            qdot = d.qvel[self._act_v]
            if self.amplifiers_on:
                self.current[:] = motor.step_current(self.current, self.volts, qdot, dt)
            else:
                self.current[:] = 0.0  # amplifier off: open circuit, no current
            d.qfrc_applied[:] = 0.0
            d.qfrc_applied[self._act_v] = motor.output_torque(self.current)
            d.qfrc_applied[self._plat_v] += self.external_wrench
            mujoco.mj_step(m, d)
        self._update_wrist_forces()
