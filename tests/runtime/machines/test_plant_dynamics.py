"""The MuJoCo plant and the CasADi model, built from the same MassParams, accelerate alike.

MuJoCo closes the loops with soft equality constraints: with impedance ``d`` the constraint
keeps a fraction ``eps = (1 - d) / d`` of the unconstrained violation, so the platform's
acceleration is that of the rigid chain plus an error proportional to ``eps`` (MuJoCo caps
``d`` at 0.9999). The test evaluates the plant at two impedances and extrapolates to the
rigid limit ``eps -> 0`` (Richardson), which removes the soft-constraint error to first
order; what remains is the second-order term and the finite-difference joint rates.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.models.geometry import wrap_angle
from rppm_opt.runtime.machines.sim.plant import Plant, PlantParams
from tests.conftest import random_poses

# MuJoCo, a peer, against the CasADi model
pytestmark = pytest.mark.integration

LAYOUTS = [
    ("8bar", ("s1", "s2", "s3", "e1", "e2", "e3")),
    ("8bar", ("e1", "s2", "e3")),
    ("6bar", ("e1", "s2", "e2")),
    ("6bar", ("s1", "e1", "s2", "e2")),
    ("5bar", ("s1", "s2")),
    ("5bar", ("e1", "e2", "s2")),
]
IMPEDANCES = (0.999, 0.9999)


def _plant_accel(plant: Plant, robot, x, v, tau, d_imp: float) -> np.ndarray:
    """MuJoCo's platform acceleration at a consistent state (joint rates by FD of the IDS)."""
    m, d = plant.model, plant.data
    m.eq_solimp[:, :3] = (d_imp, d_imp, 0.001)
    mujoco.mj_resetData(m, d)
    p3 = np.append(x, 0.0) if robot.dof == 2 else x
    v3 = np.append(v, 0.0) if robot.dof == 2 else v
    h = 1e-6
    q = dict(zip(robot.joints, robot.ik_array(p3), strict=True))
    rates = wrap_angle(robot.ik_array(p3 + h * v3) - robot.ik_array(p3 - h * v3)) / (2 * h)
    qd = dict(zip(robot.joints, rates, strict=True))
    for name, adr in plant._qadr.items():
        d.qpos[adr] = q[name]
    for name, adr in plant._dadr.items():
        d.qvel[adr] = qd[name]
    d.qpos[plant._plat_q] = x
    d.qvel[plant._plat_v] = v
    d.qfrc_applied[:] = 0.0
    d.qfrc_applied[plant._act_v] = tau
    mujoco.mj_forward(m, d)
    return d.qacc[plant._plat_v].copy()


@pytest.mark.parametrize(("mech", "act"), LAYOUTS, ids=[f"{m}-{'-'.join(a)}" for m, a in LAYOUTS])
def test_mujoco_acceleration_equals_forward_dynamics(mech, act):
    """Frictionless plant under random torques: MuJoCo's acceleration = forward_dynamics."""
    robot = ro.RPPM(mechanism=mech, actuated=act)
    params = PlantParams.frictionless()
    dyn = robot.dynamics(params.mass)
    poses = random_poses(robot, 20, seed=1, min_sine=0.25, min_inv_cond=0.05)
    plant = Plant(robot, params, poses[0])
    rng = np.random.default_rng(0)
    e1, e2 = ((1 - d) / d for d in IMPEDANCES)
    raw, rigid = 0.0, 0.0
    for pose in poses:
        x = pose.as_array()[: robot.dof]
        v = rng.normal(size=robot.dof) * 0.2
        tau = rng.uniform(-1.0, 1.0, size=len(act))
        a1, a2 = (_plant_accel(plant, robot, x, v, tau, d) for d in IMPEDANCES)
        a_rigid = (e1 * a2 - e2 * a1) / (e1 - e2)
        model = dyn.forward_dynamics(x, v, tau, friction=False)
        scale = np.abs(model).max()
        raw = max(raw, np.abs(a2 - model).max() / scale)
        rigid = max(rigid, np.abs(a_rigid - model).max() / scale)
    # at MuJoCo's stiffest impedance the soft loops cost up to ~1.5 % of the acceleration;
    # extrapolated to rigid loops the two agree to ~3e-5 (second-order soft-constraint term)
    assert raw < 3e-2
    assert rigid < 2e-4
