"""The rotors' coupling with the links they ride on, measured on the thesis trajectory.

An elbow drive rides on link 1, so its rotor turns at ``omega_1 + N qdot_e``, not ``N qdot_e``:
its kinetic energy ``J_m (omega_1 + N qdot_e)^2 / 2`` has, besides the reflected inertia's
``N^2 J_m qdot_e^2 / 2``, the cross term ``N J_m omega_1 qdot_e`` (and ``J_m omega_1^2 / 2``).
A shoulder drive sits on the base and has no such term. The model includes it
(:mod:`rppm_opt.models.dynamics`); these tests hold the model's energy against the energy
summed link by link from finite differences of the kinematics, rotors at their true rates
(:class:`tests.models.test_dynamics.EnergyFD`), and measure the share of that energy the
reflected-inertia model (the term dropped) would miss along the thesis trajectory.

Measured (``MassParams.thesis()``, the trajectory's motion sampled every 0.05 s): the dropped
term is at most 0.39 % of the kinetic energy on the 6-bar e1 s2 e2, 0.33 % on the 1-DOR
s1 e1 s2 e2, 0.31 % on the 8-bar with all six drives; 0.16 %, 0.15 % and 0.28 % of the
energy summed over the samples. At random states (``test_rotor_link_coupling_at_random_states``)
up to 0.70 %.
"""

from __future__ import annotations

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.models.geometry import wrap_angle
from rppm_opt.models.mass_params import DRIVES, MassParams
from rppm_opt.planning.trajectory import ThesisTrajectory, start_pose
from tests.conftest import random_poses
from tests.models.test_dynamics import LAYOUTS, EnergyFD

#: the thesis trajectory's motion (its segments; the pauses between carry no energy)
#: measured: the largest share at the random states below (8-bar e1 e2 e3)
WORST_RANDOM = 0.0070
MOTION = ((8.0, 4.0), (20.0, 4.0), (32.0, 4.0), (56.0, 3.0))


class _Line:
    """The motion ``x + v t`` as a trajectory (``sample``), padded to a 3-vector pose."""

    def __init__(self, x, v, dof):
        self.x, self.v, self.pad = x, v, [0.0] * (3 - dof)

    def sample(self, t):
        return np.append(self.x + self.v * t, self.pad)


def _joint_rates(robot, traj, t, h=1e-6):
    """Every joint's rate by central differences of the IDS along the trajectory."""
    d = wrap_angle(robot.ik_array(traj.sample(t + h)) - robot.ik_array(traj.sample(t - h)))
    return dict(zip(robot.joints, d / (2 * h), strict=True))


def _dropped(params, act, qd):
    """What a reflected-inertia model leaves out of T: ``N J_m w_1 qdot_e + J_m w_1^2 / 2``
    per elbow drive (it rides on link 1, turning at ``w_1 = qdot_s``)."""
    out = 0.0
    for name in act:
        if name.startswith("e"):
            k = DRIVES.index(name)
            n, j_m = params.gear_ratio[k], params.rotor_inertia[k]
            w1 = qd[f"s{name[1]}"]
            out += n * j_m * w1 * qd[name] + 0.5 * j_m * w1**2
    return out


def _measure(mech, act):
    """(model T, link-by-link T, the terms a reflected-inertia model drops) per sample."""
    robot = ro.RPPM(mechanism=mech, actuated=act)
    params = MassParams.thesis()
    dyn = robot.dynamics(params)
    fd = EnergyFD(robot, params)
    traj = ThesisTrajectory(start_pose(robot))
    rows = []
    for t in np.concatenate([np.arange(a, a + d, 0.05)[1:] for a, d in MOTION]):
        x, v = traj.sample(t), traj.velocity(t)
        dropped = _dropped(params, act, _joint_rates(robot, traj, t))
        rows.append((dyn.kinetic_energy(x, v), fd.energy_and_rates(traj.sample, t)[0], dropped))
    T_model, T_fd, dropped = np.array(rows).T
    moving = T_fd > 1e-3 * T_fd.max()  # not at a segment's ends, where the platform stands
    return T_model[moving], T_fd[moving], dropped[moving]


@pytest.mark.parametrize(
    ("mech", "act", "peak", "summed"),
    [
        ("6bar", ("e1", "s2", "e2"), 0.0039, 0.0016),
        ("6bar", ("s1", "e1", "s2", "e2"), 0.0033, 0.0015),
        ("8bar", ("s1", "s2", "s3", "e1", "e2", "e3"), 0.0031, 0.0028),
    ],
)
def test_model_energy_includes_the_rotor_link_coupling(mech, act, peak, summed):
    """Along the thesis trajectory the model's T equals the link-by-link energy (rotors at
    their true rates) to 1e-7, and the term a reflected-inertia model drops has the size the
    dynamics docstring and docs/guide/dynamics.md state (to +-0.0002 of T)."""
    T_model, T_fd, dropped = _measure(mech, act)
    assert np.all(np.abs(T_model - T_fd) <= 1e-7 * T_fd)  # measured: 2e-9
    share = np.abs(dropped) / T_fd
    assert share.max() == pytest.approx(peak, abs=2e-4)
    assert np.abs(dropped).sum() / T_fd.sum() == pytest.approx(summed, abs=2e-4)
    # the reflected inertia alone would miss it by far more than the differences' error
    assert np.abs(T_model - (T_fd - dropped)).max() > 1e3 * np.abs(T_model - T_fd).max()


def test_rotor_link_coupling_at_random_states():
    """At random states (twists of 0.3 m/s and 1.5 rad/s per axis) the term a
    reflected-inertia model drops is up to 0.7 % of the link-by-link energy, and the model's
    T equals that energy to 1e-8: the figure of the dynamics docstring."""
    worst = 0.0
    for mech, act in LAYOUTS:
        robot = ro.RPPM(mechanism=mech, actuated=act)
        params = MassParams.thesis()
        dyn = robot.dynamics(params)
        fd = EnergyFD(robot, params)
        rng = np.random.default_rng(3)
        for pose in random_poses(robot, 30, seed=3, min_sine=0.25, min_inv_cond=0.05):
            x = pose.as_array()[: robot.dof]
            v = rng.normal(size=robot.dof) * np.array([0.3, 0.3, 1.5])[: robot.dof]
            T = fd.energy(x, v)
            assert dyn.kinetic_energy(x, v) == pytest.approx(T, rel=1e-8)
            path = _Line(x, v, robot.dof)
            worst = max(worst, abs(_dropped(params, act, _joint_rates(robot, path, 0.0))) / T)
    assert worst == pytest.approx(WORST_RANDOM, abs=5e-4)


class _ElbowArmature(MassParams):
    """MassParams whose elbow drives' joint armature is ``N (N - 1) J_m``: the remaining
    ``N J_m`` of the rotor is put on link 2 (:func:`_plant_with_rotor_bodies`)."""

    def reflected_inertia(self, joint: str) -> float:
        k = DRIVES.index(joint)
        n, j_m = float(self.gear_ratio[k]), float(self.rotor_inertia[k])
        return n * n * j_m - (n * j_m if joint.startswith("e") else 0.0)


def _plant_with_rotor_bodies(params, robot):
    """Plant parameters whose MuJoCo bodies carry an elbow rotor exactly: ``J_m (w_1 + N
    qdot_e)^2 / 2 = N J_m (w_1 + qdot_e)^2 / 2 + N (N - 1) J_m qdot_e^2 / 2 - (N - 1) J_m
    w_1^2 / 2``, i.e. ``N J_m`` more on link 2 (it turns at ``w_1 + qdot_e``), ``(N - 1) J_m``
    less on link 1 and the armature ``N (N - 1) J_m``. Built from rigid bodies and MuJoCo's
    own armature, not from the model's formula."""
    from dataclasses import fields, replace

    mp = params.mass
    inertia = np.array(mp.link_inertia)
    for j in robot.branches:
        if f"e{j}" in robot.actuated:
            k = DRIVES.index(f"e{j}")
            n, j_m = mp.gear_ratio[k], mp.rotor_inertia[k]
            inertia[j - 1, 1] += n * j_m
            inertia[j - 1, 0] -= (n - 1) * j_m
    values = {f.name: getattr(mp, f.name) for f in fields(mp)}
    return replace(params, mass=_ElbowArmature(**{**values, "link_inertia": inertia}))


@pytest.mark.integration
@pytest.mark.parametrize(
    ("mech", "act"),
    [("8bar", ("s1", "s2", "s3", "e1", "e2", "e3")), ("8bar", ("e1", "s2", "e3")),
     ("6bar", ("e1", "s2", "e2")), ("6bar", ("s1", "e1", "s2", "e2"))],
)  # fmt: skip
def test_mujoco_with_rotor_bodies_accelerates_as_the_model(mech, act):
    """MuJoCo, the elbow rotors built in as bodies (:func:`_plant_with_rotor_bodies`),
    accelerates under random torques as ``forward_dynamics`` does, extrapolated to rigid
    loops (as in tests/runtime/machines/test_plant_dynamics.py): measured 7e-6 to 4e-5 of the
    acceleration; the plant with a plain ``N^2 J_m`` armature misses by 2-6 %. Built here by
    hand on the plain-armature plant (``rotor_coupling=False``), independently of the
    plant's own construction (the default, held against the model in that test)."""
    from rppm_opt.runtime.machines.sim.plant import Plant, PlantParams
    from tests.runtime.machines.test_plant_dynamics import IMPEDANCES, _plant_accel

    robot = ro.RPPM(mechanism=mech, actuated=act)
    params = PlantParams.frictionless(rotor_coupling=False)
    dyn = robot.dynamics(params.mass)
    poses = random_poses(robot, 20, seed=1, min_sine=0.25, min_inv_cond=0.05)
    plant = Plant(robot, _plant_with_rotor_bodies(params, robot), poses[0])
    rng = np.random.default_rng(0)
    e1, e2 = ((1 - d) / d for d in IMPEDANCES)
    worst = 0.0
    for pose in poses:
        x = pose.as_array()[: robot.dof]
        v = rng.normal(size=robot.dof) * 0.2
        tau = rng.uniform(-1.0, 1.0, size=len(act))
        a1, a2 = (_plant_accel(plant, robot, x, v, tau, d) for d in IMPEDANCES)
        a_rigid = (e1 * a2 - e2 * a1) / (e1 - e2)
        model = dyn.forward_dynamics(x, v, tau, friction=False)
        worst = max(worst, np.abs(a_rigid - model).max() / np.abs(model).max())
    assert worst < 2e-4  # the bound of test_plant_dynamics.py
