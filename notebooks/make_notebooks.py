"""Write the study notebooks of notebooks/ from the cells below (nbformat).

Run ``python notebooks/make_notebooks.py`` after editing a cell; ``--execute`` also runs
them in place (nbclient), so the committed notebooks can carry their figures.
"""

from __future__ import annotations

import sys
from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parent

SETUP = """\
import numpy as np
import matplotlib.pyplot as plt
import pandas as pd

import rppm_opt as ro

plt.rcParams.update({"figure.dpi": 90, "axes.grid": True, "grid.alpha": 0.3})
"""

CHAPTER5 = [
    new_markdown_cell(
        "# Thesis Chapter 5 reproduced: force capability at the thesis pose\n\n"
        "The RPPM 8-bar at pose x = 0.25 m, y = 0.18 m, phi = -15 deg, every joint limited to "
        "4.2 N m, working mode with every elbow angle negative. Three ways of loading it, as in "
        "the thesis: the non-redundant layout (three shoulders), the six-joint machine with "
        "pseudo-inverse torques, and the six-joint machine with the thesis's p-norm BFGS. "
        "rppm_opt adds the exact answer: the min-max distribution, i.e. the true capability "
        "set (a zonotope, computed in closed form)."
    ),
    new_code_cell(SETUP),
    new_markdown_cell(
        "## Tables 5.1 and 5.2 beside the exact values\n\n"
        "`thesis` is the figure printed in the thesis; `value` is what rppm_opt computes with "
        "the same method; `minmax` rows are the exact capability of the six-joint machine."
    ),
    new_code_cell(
        """\
from rppm_opt.studies.chapter5 import THESIS_POSE, THESIS_TAU_MAX, chapter5_robots, chapter5_rows

rows = chapter5_rows()
table = pd.DataFrame(
    [
        {
            "quantity": r.quantity,
            "method": r.method,
            "thesis": r.thesis,
            "value": round(r.value, 3),
            "difference %": None if r.thesis is None else round(100 * (r.value / r.thesis - 1), 2),
            "note": r.note,
        }
        for r in rows
    ]
)
table"""
    ),
    new_markdown_cell(
        "## The moment figures\n\n"
        "The thesis's moment capacities come from a sampled shading of the force polygon, so "
        "they are neither exact quantity: they sit between the **pure-moment capacity** "
        "(largest |mz| with fx = fy = 0) and the **largest |mz| anywhere** in the capability "
        "set (any force allowed). The bar chart puts the three side by side for each method."
    ),
    new_code_cell(
        """\
mz = table[table.quantity == "mz"]
pure = mz[mz.note.str.startswith("pure") | mz.note.str.startswith("exact pure")]
big = mz[mz.note.str.startswith("largest")]
methods = ["nonredundant", "pinv", "pnorm_bfgs"]
thesis = [float(big[big.method == m].thesis.iloc[0]) for m in methods]
pure_v = [float(pure[pure.method == m].value.iloc[0]) for m in methods]
big_v = [float(big[big.method == m].value.iloc[0]) for m in methods]
xs = np.arange(len(methods))
fig, ax = plt.subplots(figsize=(7, 3.8))
ax.bar(xs - 0.27, pure_v, 0.27, label="pure-moment capacity (fx = fy = 0)")
ax.bar(xs, thesis, 0.27, label="thesis figure")
ax.bar(xs + 0.27, big_v, 0.27, label="largest |mz| anywhere in the set")
ax.set_xticks(xs, ["non-redundant\\n(s1 s2 s3)", "pseudo-inverse\\n(all six)", "p-norm BFGS\\n(all six; exact set)"])
ax.set_ylabel("moment (N m)")
ax.set_title("Moment capability at the thesis pose: the thesis figure lies between two exact values")
ax.legend(fontsize=8, loc="upper left")
plt.show()"""
    ),
    new_markdown_cell(
        "## Force polygons (mz = 0)\n\n"
        "Drawn around the platform centre; the shading is the moment still available in both "
        "senses at each force of the exact polygon."
    ),
    new_code_cell(
        """\
from rppm_opt.figures.capability import plot_force_polygons

nonred, full = chapter5_robots()
fig = plot_force_polygons(
    full,
    THESIS_POSE,
    THESIS_TAU_MAX,
    methods=("nonredundant", "pinv", "pnorm_bfgs", "minmax"),
    nonredundant=nonred,
    n_angles=90,
    title="Force polygons at the thesis pose (mz = 0), tau_max = 4.2 N m",
)
plt.show()"""
    ),
    new_markdown_cell(
        "## Joint torques against load angle (Figures 5.3-5.7)\n\n"
        "At each load angle the platform carries the method's capacity in that direction. "
        "Non-redundant and pseudo-inverse: one joint at its limit at a time. Optimised "
        "(min-max): at least two joints at the limit."
    ),
    new_code_cell(
        """\
from rppm_opt.figures.capability import plot_torques_vs_angle

a3, a6 = nonred.wrench_matrix(THESIS_POSE), full.wrench_matrix(THESIS_POSE)
fig = plot_torques_vs_angle(
    [
        ("nonredundant", a3, nonred.actuated),
        ("pinv", a6, full.actuated),
        ("minmax", a6, full.actuated),
    ],
    THESIS_TAU_MAX,
    n_angles=121,
    title="Joint torques at the capacity in each load direction (mz = 0); dashed: limits",
)
plt.show()"""
    ),
    new_markdown_cell(
        "## The worked example of section 5.5.3\n\n"
        "Unit force along +x. The thesis's BFGS torques (p = 50, loose tolerances) have a "
        "largest magnitude of 0.05528 N m; the exact min-max torques are at or below it."
    ),
    new_code_cell(
        """\
thesis_bfgs = np.array([-0.05528, -0.04490, 0.05213, 0.00771, -0.05517, 0.05397])
exact = ro.distribute(a6, np.array([1.0, 0.0, 0.0]), THESIS_TAU_MAX, method="minmax")
pd.DataFrame(
    {"thesis BFGS (N m)": thesis_bfgs, "exact min-max (N m)": np.round(exact.tau, 5)},
    index=full.actuated,
).T.assign(max_abs=lambda d: d.abs().max(axis=1))"""
    ),
    new_markdown_cell(
        "## The same numbers from a pose sweep\n\n"
        "The sweep engine of the workspace studies, evaluated at this one pose, gives the "
        "exact values above (pure fx, fy, mz capacity and the worst-case force)."
    ),
    new_code_cell(
        """\
from rppm_opt.studies import sweep

ds = sweep(["8bar-a", "8bar-3dor"], poses=[list(THESIS_POSE)], progress=False)
ds[["capacity", "worst_force", "moment_ccw", "max_moment_ccw"]].isel(pose=0).to_dataframe()[
    ["capacity", "worst_force", "moment_ccw", "max_moment_ccw"]
].unstack("direction")["capacity"].assign(worst_force=ds.worst_force.isel(pose=0).values)"""
    ),
    new_markdown_cell(
        "## Checks\n\n"
        "The claims of this notebook, each against an independent computation: one LP per "
        "direction (HiGHS) for the exact capacities, the thesis's figures for the rest."
    ),
    new_code_cell(
        """\
from scipy.optimize import linprog


def lp_capacity(A, tau_max, d):  # max t with A tau = t d, |tau_i| <= tau_max (HiGHS)
    n = A.shape[1]
    res = linprog(np.r_[np.zeros(n), -1.0], A_eq=np.c_[A, -np.asarray(d, float)],
                  b_eq=np.zeros(3), bounds=[(-tau_max, tau_max)] * n + [(None, None)],
                  method="highs", options={"primal_feasibility_tolerance": 1e-10})
    return res.x[-1]


for q, d in (("fx", (1, 0, 0)), ("fy", (0, 1, 0))):
    cap = [r.value for r in rows if r.quantity == q and r.method == "minmax"][0]
    assert abs(cap - lp_capacity(a6, THESIS_TAU_MAX, d)) < 1e-9 * cap
    assert cap >= [r.thesis for r in rows if r.quantity == q and r.method == "pnorm_bfgs"][0]
for i, m in enumerate(methods):  # the moment figures lie between the two exact quantities
    assert pure_v[i] < thesis[i] < big_v[i], m
assert np.abs(exact.tau).max() < 0.05504  # section 5.5.3: the exact optimum is below the BFGS
swept = ds.sel(layout="8bar-3dor").isel(pose=0)  # the sweep engine against the LP too
for name, d in zip(swept.direction.values, swept.direction_wrench.values):
    ref = lp_capacity(a6, THESIS_TAU_MAX, d)
    assert abs(float(swept.capacity.sel(direction=name)) - ref) < 1e-9 * ref, name
print("checks passed")"""
    ),
]

WORKSPACE = [
    new_markdown_cell(
        "# Workspace studies of the 8-bar: capability maps of every layout\n\n"
        "Capacity maps for the 4 non-redundant and the 6 redundant 8-bar actuation layouts "
        "(thesis presets), the best layout in each region, the gain from redundancy, the "
        "singular regions and the kinematic workspace with and without the joint limits.\n\n"
        "Every joint is limited to 4.2 N m. **Worst-case force** is the largest force "
        "magnitude the platform can carry in *every* direction of the plane at zero moment "
        "(the radius of the largest circle inside the force polygon). Poses are *usable* when "
        "every branch reaches, no actuated joint is singular, every joint is outside its "
        "blocked range (IR sensors, wrist cable) and no base is under the platform."
    ),
    new_code_cell(SETUP),
    new_code_cell(
        """\
from rppm_opt.models import NONREDUNDANT_8BAR, REDUNDANT_8BAR
from rppm_opt.problems.batch import PoseStatus
from rppm_opt.figures.sweep import plot_map
from rppm_opt.studies import sweep, workspace

LAYOUTS = list(NONREDUNDANT_8BAR) + list(REDUNDANT_8BAR)
PHI = [-np.pi / 12, 0.0, np.pi / 6]
ds = sweep(LAYOUTS, x="0:0.5:101", y="-0.1:0.45:111", phi=PHI, progress=False)
usable = (ds.status == PoseStatus.OK) & ds.within_joint_limits & ds.collision_free
print(f"{ds.status.size:,} poses swept")
pd.DataFrame(
    {
        "actuated": ds.actuated.values,
        "DOR": ds.dor.values,
        "median worst-case force (N)": ds.worst_force.where(usable).median(("phi", "y", "x")).values.round(1),
        "usable area fraction": usable.mean(("phi", "y", "x")).values.round(3),
    },
    index=ds.layout.values,
)"""
    ),
    new_markdown_cell(
        "## Capacity maps at phi = -15 deg\n\n"
        "Light grey: unreachable. Dark grey: singular. Hatched: reachable but outside the "
        "joint limits or colliding with a base. Triangles: the bases. One colour scale."
    ),
    new_code_cell(
        """\
vmax = float(ds.worst_force.max())
fig, axes = plt.subplots(2, 5, figsize=(24, 9.5))
for ax, lab in zip(axes.flat, LAYOUTS):
    plot_map(ds, "worst_force", layout=lab, phi=PHI[0], ax=ax, vmax=vmax)
fig.suptitle("Worst-case force capacity (N) of each 8-bar layout, phi = -15 deg, 4.2 N m per joint")
fig.tight_layout()
plt.show()"""
    ),
    new_markdown_cell("## Pure-direction capacities of the thesis machine (all six actuated)"),
    new_code_cell(
        """\
fig, axes = plt.subplots(1, 3, figsize=(16, 4.8))
for ax, d in zip(axes, ["fx", "fy", "mz"]):
    plot_map(ds, "capacity", layout="8bar-3dor", phi=PHI[0], direction=d, ax=ax)
fig.suptitle("8bar-3dor: capacity along pure fx (N), fy (N) and mz (N m), phi = -15 deg")
fig.tight_layout()
plt.show()"""
    ),
    new_markdown_cell(
        "## Best layout per region\n\n"
        "At each usable pose, the layout with the largest worst-case force: among the "
        "non-redundant layouts (left) and among the 1-DOR layouts, four actuators (right). "
        "Adding an actuator never lowers a capacity (the wrench set only grows), so among all "
        "redundant layouts the all-six machine wins everywhere; the comparison that tells "
        "layouts apart is at equal actuator count."
    ),
    new_code_cell(
        """\
from matplotlib.colors import ListedColormap
from matplotlib.patches import Patch

def best_map(ax, names, phi):
    sub = ds.sel(layout=names, phi=phi)
    wf = sub.worst_force.where(usable.sel(layout=names, phi=phi))
    ok = wf.notnull().any("layout")
    best = wf.fillna(-1).argmax("layout").where(ok)
    colours = plt.get_cmap("tab10").colors[: len(names)]
    xs, ys = ds.x.values, ds.y.values
    ax.imshow(np.where(ok, np.nan, 0.93), origin="lower", extent=(xs[0], xs[-1], ys[0], ys[-1]), cmap="gray", vmin=0, vmax=1)
    ax.imshow(best, origin="lower", extent=(xs[0], xs[-1], ys[0], ys[-1]), cmap=ListedColormap(colours), vmin=-0.5, vmax=len(names) - 0.5, interpolation="nearest")
    ax.legend(handles=[Patch(color=c, label=f"{n} ({ds.sel(layout=n).actuated.item()})") for c, n in zip(colours, names)], fontsize=7, loc="lower center", bbox_to_anchor=(0.5, -0.42), ncol=2)
    ax.set_xlabel("platform centre x (m)")
    ax.set_ylabel("platform centre y (m)")

fig, axes = plt.subplots(1, 2, figsize=(13, 6.5))
best_map(axes[0], list(NONREDUNDANT_8BAR), PHI[0])
axes[0].set_title("Best non-redundant layout (largest worst-case force), phi = -15 deg")
best_map(axes[1], ["8bar-1dor-s", "8bar-1dor-se", "8bar-1dor-e"], PHI[0])
axes[1].set_title("Best 1-DOR layout (four actuators), phi = -15 deg")
fig.tight_layout()
plt.show()"""
    ),
    new_markdown_cell(
        "## Gain from redundancy\n\n"
        "Worst-case force of the all-six machine (3-DOR) divided by the best non-redundant "
        "layout at the same pose, over the usable poses of both."
    ),
    new_code_cell(
        """\
best_nr = ds.worst_force.sel(layout=list(NONREDUNDANT_8BAR)).where(usable.sel(layout=list(NONREDUNDANT_8BAR))).max("layout")
full = ds.worst_force.sel(layout="8bar-3dor").where(usable.sel(layout="8bar-3dor"))
gain = (full / best_nr).where(best_nr > 0)
fig, axes = plt.subplots(1, 2, figsize=(13, 4.8))
g0 = gain.sel(phi=PHI[0])
im = axes[0].imshow(g0, origin="lower", extent=(ds.x[0], ds.x[-1], ds.y[0], ds.y[-1]), cmap="magma", vmin=1, vmax=float(np.nanpercentile(gain, 99)))
fig.colorbar(im, ax=axes[0], label="gain (3-DOR / best non-redundant)")
axes[0].set_title("Gain from full redundancy, phi = -15 deg")
axes[0].set_xlabel("platform centre x (m)")
axes[0].set_ylabel("platform centre y (m)")
for phi in PHI:
    v = gain.sel(phi=phi).values.ravel()
    axes[1].hist(v[np.isfinite(v)], bins=60, range=(1, 6), histtype="step", lw=1.5, label=f"phi = {np.degrees(phi):.0f} deg")
axes[1].set_xlabel("gain (3-DOR / best non-redundant), -")
axes[1].set_ylabel("number of poses")
axes[1].set_title("Distribution of the gain over the usable poses")
axes[1].legend()
fig.tight_layout()
plt.show()
print("median gain:", float(np.nanmedian(gain)))"""
    ),
    new_markdown_cell(
        "## Singular regions\n\n"
        "Inverse condition number of the wrench matrix (moment row divided by the platform "
        "circumradius), log scale: near 0 the platform gains a free motion or a joint weight "
        "blows up. The non-redundant layouts have curves of singularity inside the workspace; "
        "the redundant ones keep away from them."
    ),
    new_code_cell(
        """\
from matplotlib.colors import LogNorm

fig, axes = plt.subplots(1, 4, figsize=(22, 4.8))
for ax, lab in zip(axes, ["8bar-a", "8bar-b", "8bar-1dor-s", "8bar-3dor"]):
    ic = ds.inverse_condition.sel(layout=lab, phi=PHI[0]).clip(min=1e-4)
    im = ax.imshow(ic, origin="lower", extent=(ds.x[0], ds.x[-1], ds.y[0], ds.y[-1]), norm=LogNorm(1e-3, 1), cmap="cividis")
    sing = ds.status.sel(layout=lab, phi=PHI[0]).isin([PoseStatus.SINGULAR, PoseStatus.DEGENERATE])
    if sing.any():
        yy, xx = np.nonzero(sing.values)
        ax.plot(ds.x.values[xx], ds.y.values[yy], "r.", ms=3, label="singular / degenerate")
        ax.legend(fontsize=8)
    ax.set_title(f"{lab} ({ds.sel(layout=lab).actuated.item()})")
    ax.set_xlabel("platform centre x (m)")
    ax.set_ylabel("platform centre y (m)")
    fig.colorbar(im, ax=ax, label="inverse condition number (-)")
fig.suptitle("Conditioning at phi = -15 deg")
fig.tight_layout()
plt.show()
near = (ds.inverse_condition < 1e-2) & (ds.status != PoseStatus.UNREACHABLE)
pd.DataFrame(
    {
        "near-singular fraction (inverse condition < 0.01)": (near.sum(("phi", "y", "x")) / (ds.status != PoseStatus.UNREACHABLE).sum(("phi", "y", "x"))).values.round(4),
        "grid points flagged singular or degenerate": ds.status.isin([PoseStatus.SINGULAR, PoseStatus.DEGENERATE]).sum(("phi", "y", "x")).values,
    },
    index=ds.layout.values,
)"""
    ),
    new_markdown_cell(
        "## Kinematic workspace against orientation (thesis Figures 2.2 and 2.3)\n\n"
        "Area of platform-centre positions every branch reaches, against phi, with no joint "
        "limits and with the hardware's blocked ranges and the base collision check."
    ),
    new_code_cell(
        """\
ws = workspace("8bar-3dor", phi="-1.5708:1.5708:37", resolution=0.005, progress=False)
fig, axes = plt.subplots(1, 3, figsize=(17, 4.6))
axes[0].plot(np.degrees(ws.phi), 1e4 * ws.area, "o-", label="no joint limits")
axes[0].plot(np.degrees(ws.phi), 1e4 * ws.area_limited, "s-", label="joint limits + base collisions")
axes[0].set_xlabel("platform orientation phi (deg)")
axes[0].set_ylabel("reachable area (cm$^2$)")
axes[0].set_title("Workspace area against orientation")
axes[0].legend()
for ax, phi in zip(axes[1:], [0.0, np.pi / 4]):
    s = ws.sel(phi=phi, method="nearest")
    code = s.reachable.astype(int) + s.reachable_limited.astype(int)
    ax.imshow(code, origin="lower", extent=(ws.x[0], ws.x[-1], ws.y[0], ws.y[-1]), cmap=ListedColormap(["white", "0.75", "tab:green"]), vmin=-0.5, vmax=2.5)
    ax.set_title(f"phi = {np.degrees(float(s.phi)):.0f} deg: green usable, grey only without limits")
    ax.set_xlabel("platform centre x (m)")
    ax.set_ylabel("platform centre y (m)")
fig.tight_layout()
plt.show()"""
    ),
    new_markdown_cell(
        "## Checks\n\n"
        "The claims of this notebook, each against an independent computation: LPs on the "
        "model's wrench matrices for the swept worst-case force, the subset property of "
        "redundant layouts, and a Monte-Carlo estimate of the workspace area."
    ),
    new_code_cell(
        """\
from scipy.optimize import linprog, minimize_scalar


def lp_radius(A, th):  # force capacity along load angle th at mz = 0 (HiGHS)
    n = A.shape[1]
    d = np.array([np.cos(th), np.sin(th), 0.0])
    res = linprog(np.r_[np.zeros(n), -1.0], A_eq=np.c_[A, -d], b_eq=np.zeros(3),
                  bounds=[(-4.2, 4.2)] * n + [(None, None)], method="highs",
                  options={"primal_feasibility_tolerance": 1e-10})
    return res.x[-1]


rng = np.random.default_rng(0)
ok = np.argwhere((ds.status.sel(layout="8bar-c") == PoseStatus.OK).values)
for i, j, k in ok[rng.choice(len(ok), 6, replace=False)]:
    p = ds.sel(layout="8bar-c").isel(phi=i, y=j, x=k)
    A = ro.RPPM.preset("8bar-c").wrench_matrix(ro.Pose(float(p.x), float(p.y), float(p.phi)))
    # the worst-case force is the smallest LP radius over the load angle (sampled, refined)
    th = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    best = th[np.argmin([lp_radius(A, t) for t in th])]
    step = th[1]
    low = minimize_scalar(lambda t: lp_radius(A, t), bounds=(best - step, best + step),
                          method="bounded", options={"xatol": 1e-10}).fun
    assert abs(float(p.worst_force) - low) < 1e-7 * low, (float(p.worst_force), low)
# adding actuators only adds generators to the zonotope: the gain can never fall below 1
assert float(gain.min()) >= 1.0 - 1e-12
# workspace area at phi = 0 against a Monte-Carlo estimate with the IDS
robot = ro.RPPM.thesis()
pts = rng.uniform((-0.1, -0.2), (0.6, 0.6), size=(20000, 2))
hits = 0
for x, y in pts:
    try:
        robot.ik(ro.Pose(x, y, 0.0))
        hits += 1
    except ro.RPPMError:
        pass
area_mc = hits / len(pts) * 0.7 * 0.8
area = float(ws.area.sel(phi=0.0, method="nearest"))
assert abs(area - area_mc) < 4 * np.sqrt(area_mc * 0.56 / len(pts)) + 0.01 * area, (area, area_mc)
print(f"checks passed (area {1e4 * area:.1f} cm2, Monte-Carlo {1e4 * area_mc:.1f} cm2)")"""
    ),
]

CONTROL = [
    new_markdown_cell(
        "# A control run studied from its log\n\n"
        "The simulated 6-bar of the thesis's experiments (branches 1 and 2, e1 s2 e2 "
        "actuated) under the PID joint-space controller along the thesis test trajectory "
        "(59 s at 1 kHz). Everything below is read from the run log: tracking errors, wrist "
        "forces, the joint torques against their 4.2 N m limit, and the force capability "
        "along the path from a pose sweep of the logged poses. The machine is the default "
        "one, calibrated against the thesis's PID runs (notebook 04)."
    ),
    new_code_cell(SETUP),
    new_code_cell(
        """\
from rppm_opt.runtime import simulate

robot = ro.RPPM.preset("6bar")
run = simulate(robot, controller="pid", trajectory="thesis", duration=59.0, seed=0)
log = run.log
pd.Series({k: v for k, v in run.summary.items() if not isinstance(v, (dict, list))}, name="summary").to_frame()"""
    ),
    new_markdown_cell(
        "## Tracking errors\n\n"
        "Desired minus measured platform pose (measured: forward displacement from the "
        "encoders) and desired minus true pose (the simulator's ground truth, which includes "
        "the homing and backlash errors the encoders cannot see)."
    ),
    new_code_cell(
        """\
t = log["t"].to_numpy()
fig, axes = plt.subplots(3, 1, figsize=(11, 7.5), sharex=True)
for ax, (c, unit, k) in zip(axes, [("x", "mm", 1e3), ("y", "mm", 1e3), ("phi", "mrad", 1e3)]):
    ax.plot(t, k * (log[f"{c}_d"] - log[c]), lw=1, label="desired - measured")
    ax.plot(t, k * (log[f"{c}_d"] - log[f"{c}_true"]), lw=1, alpha=0.8, label="desired - true")
    ax.set_ylabel(f"{c} error ({unit})")
axes[0].legend(loc="upper right", fontsize=8)
axes[0].set_title("Platform tracking error, 6-bar PID, thesis trajectory")
axes[-1].set_xlabel("time (s)")
fig.tight_layout()
plt.show()"""
    ),
    new_markdown_cell("## Wrist forces measured by the load cells"),
    new_code_cell(
        """\
fig, ax = plt.subplots(figsize=(11, 3.6))
for w in ("w1", "w2"):
    ax.plot(t, np.hypot(log[f"fx_{w}"], log[f"fy_{w}"]), lw=1, label=f"|f| at {w} (measured)")
    ax.plot(t, np.hypot(log[f"fx_true_{w}"], log[f"fy_true_{w}"]), lw=1, alpha=0.6, label=f"|f| at {w} (true)")
ax.set_xlabel("time (s)")
ax.set_ylabel("wrist force magnitude (N)")
ax.set_title("Wrist forces during the run")
ax.legend(ncol=2, fontsize=8)
fig.tight_layout()
plt.show()"""
    ),
    new_markdown_cell(
        "## Joint torques against their limits\n\n"
        "Commanded torque of each actuated joint as a fraction of the 4.2 N m limit, and the "
        "motor voltages."
    ),
    new_code_cell(
        """\
TAU_MAX = 4.2
fig, axes = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
for q in robot.actuated:
    axes[0].plot(t, log[f"tau_{q}"] / TAU_MAX, lw=1, label=q)
    axes[1].plot(t, log[f"v_{q}"], lw=1, label=q)
axes[0].axhline(1, color="k", ls="--", lw=0.8)
axes[0].axhline(-1, color="k", ls="--", lw=0.8)
axes[0].set_ylabel("torque / limit (-)")
axes[0].set_title("Commanded joint torques relative to the 4.2 N m limit (dashed)")
axes[1].set_ylabel("voltage (V)")
axes[1].set_xlabel("time (s)")
axes[0].legend(ncol=3, fontsize=8)
fig.tight_layout()
plt.show()
print("largest |torque| / limit:", float(np.abs(log[[f"tau_{q}" for q in robot.actuated]]).max().max() / TAU_MAX))"""
    ),
    new_markdown_cell(
        "## Force capability along the path\n\n"
        "The logged true poses (every 100th cycle) swept as a pose list: the worst-case force "
        "the 6-bar could carry at each instant, beside the largest measured wrist force."
    ),
    new_code_cell(
        """\
from rppm_opt.studies import sweep

path = log[["x_true", "y_true", "phi_true"]].to_numpy()[::100]
cap = sweep(robot, poses=path, progress=False).isel(layout=0)
fig, ax = plt.subplots(figsize=(11, 3.6))
ax.plot(t[::100], cap.worst_force, label="worst-case force capacity at the pose (N)")
ax.plot(t, np.maximum(np.hypot(log.fx_w1, log.fy_w1), np.hypot(log.fx_w2, log.fy_w2)), lw=0.8, label="largest measured wrist force (N)")
ax.set_yscale("log")
ax.set_xlabel("time (s)")
ax.set_ylabel("force (N)")
ax.set_title("Capability margin along the thesis trajectory (6-bar, 4.2 N m per joint)")
ax.legend(fontsize=8)
fig.tight_layout()
plt.show()
print("status along the path:", dict(zip(*np.unique(cap.status, return_counts=True))))"""
    ),
]

CONTROL += [
    new_markdown_cell(
        "## The distribution in the loop: the 8-bar holding a load\n\n"
        "The thesis machine (all six joints actuated) follows the first 20 s of the thesis "
        "trajectory under hybrid position/force control while it holds a constant external "
        "load of 20 N along x and 0.5 N m. Every cycle the distribution solver is warm-started "
        "from the previous one. Run twice: min-max torques and pseudo-inverse torques."
    ),
    new_code_cell(
        """\
from rppm_opt.runtime.control.hybrid import HybridController
from rppm_opt.runtime.control.wrench_profile import WrenchProfile

robot8 = ro.RPPM.thesis()
LOAD = np.array([20.0, 0.0, 0.5])
runs8 = {}
for method in ("minmax", "pinv"):
    ctrl = HybridController(wrench=WrenchProfile.hold(LOAD), method=method, limits=TAU_MAX,
                            force_space="internal")
    runs8[method] = simulate(robot8, ctrl, "thesis", duration=20.0, seed=0,
                             external_wrench=LOAD, overrun_burst=None)
log8 = runs8["minmax"].log
t8 = log8["t"].to_numpy()
fig, axes = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True)
for q in robot8.actuated:
    axes[0].plot(t8, log8[f"tau_des_{q}"] / TAU_MAX, lw=1, label=q)
axes[0].plot(t8, runs8["pinv"].log["pinv_peak_nm"] / TAU_MAX, "k:", lw=1.2, label="pinv peak")
for sign in (1, -1):
    axes[0].axhline(sign, color="k", ls="--", lw=0.8)
axes[0].set_ylabel("torque / limit (-)")
axes[0].set_title("Min-max distribution of the held load, per cycle (dashed: the 4.2 N m limit)")
axes[0].legend(ncol=7, fontsize=8)
for c, unit in (("fx", "N"), ("mz", "N m")):
    axes[1].plot(t8, log8[f"wrench_m_{c}"], lw=1, label=f"measured {c} ({unit})")
    axes[1].plot(t8, log8[f"wrench_d_{c}"], "--", lw=1, label=f"requested {c} ({unit})")
axes[1].set_title("Platform wrench of the branches, from the wrist cells, against the request")
axes[1].set_xlabel("time (s)")
axes[1].legend(ncol=4, fontsize=8)
fig.tight_layout()
plt.show()
pd.DataFrame(
    {m: {"peak distribution torque (N m)": r.summary["peak_tau_des_nm"],
         "peak commanded torque (N m)": r.summary["max_torque_nm"],
         "solve p50 (us)": r.summary["dist_solve_us"]["p50"],
         "solve p99 (us)": r.summary["dist_solve_us"]["p99"],
         "cycle p99 (us)": r.summary["cycle_compute_us"]["p99"]}
     for m, r in runs8.items()}
).round(3)"""
    ),
    new_markdown_cell(
        "## Checks\n\n"
        "The claims of this notebook, each against an independent figure: the thesis's PID "
        "tracking, the load the simulator applied, and the pseudo-inverse."
    ),
    new_code_cell(
        """\
from rppm_opt.runtime.machines.sim.machine import SensorParams

assert run.summary["stop_reason"] == "completed"
assert run.summary["max_joint_error_rad"] <= 1.5 * 0.025  # thesis PID ~0.025 rad, x1.5
mm, pv = runs8["minmax"].summary, runs8["pinv"].summary
assert mm["stop_reason"] == pv["stop_reason"] == "completed"
assert mm["peak_tau_des_nm"] < pv["peak_tau_des_nm"]  # min-max never above pinv
# the branches' wrench, measured by six cells, balances the applied load within the sensor model
bound = 6 * SensorParams().cell_error_bound(float(np.abs(LOAD[:2]).max()) / 2) + 0.35 * 0.5
settled = log8[log8.t > 0.5][["wrench_m_fx", "wrench_m_fy"]].to_numpy()
assert np.all(np.abs(settled + LOAD[:2]) < bound)
print("checks passed")"""
    ),
]

TWIN = [
    new_markdown_cell(
        "# The simulated machine against the lab's\n\n"
        "The default simulated machine errs like the lab's: the drives' Coulomb and viscous "
        "friction, wrist and bearing friction, gear backlash as mechanics where a play is set "
        "(a motor-side rotor behind a dead zone, the encoders on the motor side; the "
        "calibration found rigid gears fit best), the load-cell conditioners' filters (the "
        "data sheet's 2-pole Butterworth, DC to 220 Hz) and one cycle between reading the "
        "encoders and applying the voltages. Its unstated parameters were calibrated against "
        "the thesis's two PID experiments (the actuators alone, then the 6-bar); the hybrid "
        "run was kept out and validates. `docs/guide/simulated-machine.md` lists every "
        "parameter and its source, and `benchmarks/calibration/search.md` every candidate "
        "of the search. This notebook reads the three experiments on four sensor seeds from "
        "the repository's cache (`benchmarks/calibration`; uncached, a 59 s run costs "
        "15-40 s), puts each figure beside the thesis's with the seed spread, and sweeps "
        "the hybrid's force gain K_F and both controllers' integral clamps."
    ),
    new_code_cell(SETUP),
    new_code_cell(
        """\
from rppm_opt.studies.lab.calibrate import (
    EXPERIMENTS,
    cached_figures,
    compare,
    kf_sweep,
    run_experiment,
)
from rppm_opt.figures.lab import plot_clamp_sweep, plot_kf_sweep

CACHE = "../benchmarks/calibration"
SEEDS = (0, 1, 2, 3)
rows = {(name, seed): compare(name, cached_figures(
            name, duration=40.0 if name == "actuators" else 59.0, seed=seed, cache_dir=CACHE))
        for name in EXPERIMENTS for seed in SEEDS}
table = pd.DataFrame(
    [{"experiment": r.experiment, "quantity": f"{r.quantity} ({r.unit})", "seed": seed,
      "thesis": r.thesis, "simulated": r.sim, "ratio": r.ratio, "asked": f"x{r.factor:g}",
      "within": r.within} for (name, seed), rs in rows.items() for r in rs]
)
spread = table.groupby(["experiment", "quantity"], sort=False).agg(
    thesis=("thesis", "first"), sim_min=("simulated", "min"), sim_max=("simulated", "max"),
    ratio_min=("ratio", "min"), ratio_max=("ratio", "max"), seeds_within=("within", "sum"))
spread.round(4)"""
    ),
    new_markdown_cell(
        "## The curves\n\n"
        "Joint errors, platform errors and voltages of the PID run on the 6-bar (seed 0, run "
        "here: about a minute), with the thesis's maxima marked at the times it reports "
        "them (crosses)."
    ),
    new_code_cell(
        """\
log = run_experiment("pid").log
t = log["t"].to_numpy()
thesis = {f.quantity: f for f in EXPERIMENTS["pid"].figures}
fig, axes = plt.subplots(4, 1, figsize=(11, 10), sharex=True)
for j in ("e1", "s2", "e2"):
    axes[0].plot(t, log[f"qd_{j}"] - log[f"q_{j}"], lw=0.8, label=j)
    axes[3].plot(t, log[f"v_{j}"], lw=0.8, label=j)
for c, k in (("x", 1e3), ("y", 1e3)):
    axes[1].plot(t, k * (log[f"{c}_d"] - log[c]), lw=0.8, label=f"{c} (mm)")
axes[2].plot(t, log["phi_d"] - log["phi"], lw=0.8, label="phi")
marks = [(0, "joint_error", 1), (1, "x_error", 1e3), (1, "y_error", 1e3),
         (2, "orientation_error", 1), (3, "voltage", 1)]
for ax, q, k in marks:
    f = thesis[q]
    axes[ax].plot([f.at_s, f.at_s], [k * f.value, -k * f.value], "kx", ms=9)
for ax, lab in zip(axes, ("joint error (rad)", "platform error (mm)", "orientation (rad)",
                          "voltage (V)")):
    ax.set_ylabel(lab)
    ax.legend(loc="upper right", fontsize=8, ncol=3)
axes[0].set_title("PID on the calibrated 6-bar, thesis trajectory (crosses: thesis maxima)")
axes[-1].set_xlabel("time (s)")
fig.tight_layout()
plt.show()"""
    ),
    new_markdown_cell(
        "## The hybrid run's position errors against K_F\n\n"
        "The thesis ran the hybrid law at K_F = 0.875 and reports that above about K_F = 1 "
        "the position errors grew large: a statement about the hybrid run's errors. The "
        "force term is read as Eq. 3.14 writes it, `K_F * integral(tau_err dt)` (K_F in "
        "1/s), so the sweep runs the hybrid experiment at each gain and reports its largest "
        "joint error (875 1/s is the earlier per-cycle reading of 0.875)."
    ),
    new_code_cell(
        """\
sweep = kf_sweep(cache_dir=CACHE)
plot_kf_sweep(sweep)
plt.show()
pd.DataFrame({"K_F (1/s)": sweep.kf, "max joint error (rad)": sweep.joint_error,
              "max x error (m)": sweep.figure("x_error"),
              "max orientation error (rad)": sweep.figure("orientation_error"),
              "run": sweep.stop_reasons}).round(4)"""
    ),
    new_markdown_cell(
        "## The thesis runs against the integral clamps\n\n"
        "The thesis states no clamp for either integral; the toolkit assumes 1.0 N m for "
        "the PID's (`PIDGains.integral_limit_nm`) and 4.2 N m for the hybrid's force term "
        "(`HybridGains.force_limit_nm`). Each sweep runs its thesis experiment at several "
        "clamps (cached): simulated / thesis per figure, the seeds' range as bars, the "
        "agreement band shaded. It shows how much the figures depend on a value the thesis "
        "does not give; it does not choose one."
    ),
    new_code_cell(
        """\
from rppm_opt.studies.lab.calibrate import clamp_sweep

clamps = {name: clamp_sweep(seeds=(0,), cache_dir=CACHE, experiment=name)
          for name in ("pid", "hybrid")}
for name, sw in clamps.items():
    plot_clamp_sweep(sw)
    plt.show()
    t = pd.DataFrame(sw.mean_ratios(), columns=sw.quantities,
                     index=pd.Index(sw.clamps, name=f"{name} clamp (N m)"))
    t["all within"] = sw.within().sum(axis=1)
    display(t.round(2))"""
    ),
    new_markdown_cell(
        "## What the model buys at speed\n\n"
        "The whole thesis trajectory at 1x, 2x and 3x speed along the same path, PID and "
        "hybrid, with the thesis's laws and with the model's feed-forward "
        "(`feedforward=\"model\"`: inverse dynamics of the desired motion plus the "
        "calibrated friction, the passive wrists' ramped in over 0.3 rad/s); cached."
    ),
    new_code_cell(
        """\
from rppm_opt.studies.lab.calibrate import feedforward_comparison

ff_rows = feedforward_comparison("pid", cache_dir=CACHE) + feedforward_comparison(
    "hybrid", cache_dir=CACHE)
ff = pd.DataFrame(ff_rows).set_index(["controller", "speed", "feedforward"])
ff.round(4)"""
    ),
    new_markdown_cell(
        "## Checks\n\n"
        "Each PID figure within a factor 1.5 of the thesis's on every seed (the "
        "calibration's own runs, seed 0, and three seeds it never saw), each hybrid figure "
        "(not used in the calibration) within a factor 2 on every seed except those the "
        "guide page lists as not matched, with the reason; and the model's feed-forward "
        "cutting the PID's joint error at every speed."
    ),
    new_code_cell(
        """\
from rppm_opt.studies.lab.calibrate import KNOWN_MISMATCHES

bad = table[~table.within & ~table.apply(
    lambda r: (r.experiment, r.quantity.split(" (")[0]) in KNOWN_MISMATCHES, axis=1)]
assert bad.empty, bad
print("known mismatches:", sorted(KNOWN_MISMATCHES))
for speed in (1.0, 2.0, 3.0):  # the model cuts the PID's joint error at every speed
    pid = ff.sort_index().loc["pid", speed]
    assert pid.loc["model", "max_joint_error_rad"] < 0.5 * pid.loc["none", "max_joint_error_rad"]
print("checks passed")"""
    ),
]


REDUNDANCY = [
    new_markdown_cell(
        "# What redundancy buys: minimum motion times of every layout\n\n"
        "The same machine, the same torque limits (4.2 N m per actuator, less each drive's "
        "Coulomb friction) and the same masses (`MassParams.thesis()`); only the actuation "
        "layout changes. For each 8-bar and 6-bar preset: the time-optimal traversal of the "
        "thesis test trajectory's path without its pauses (a convex SOCP, Clarabel, globally "
        "optimal on its grid), the same with the amplifiers' 12 V range (IPOPT from the "
        "convex solution), and a set of minimum-time point-to-point moves (direct "
        "collocation, IPOPT). Every plan is re-checked between its grid points "
        "(`check_plan`). The reason for each time is in which joints saturate."
    ),
    new_code_cell(SETUP),
    new_code_cell(
        """\
from rppm_opt.models import PRESETS
from rppm_opt.figures.plan import phase_plane_figure
from rppm_opt.planning import Path, plan_path
from rppm_opt.studies.redundancy import compare_layouts

names = [n for n in PRESETS if n.startswith(("8bar", "6bar"))]
torque = compare_layouts(names, grid=200, moves=False)
volts = compare_layouts(names, grid=200, moves=False, voltage=12.0)
paths = torque[["preset", "mechanism", "actuators", "dor"]].copy()
paths["thesis path, torque limits (s)"] = torque["path_s"].round(3)
paths["saturating"] = torque["path_saturating"]
paths["with 12 V (s)"] = volts["path_s"].round(3)
paths["saturating at 12 V"] = volts["path_saturating"]
paths"""
    ),
    new_markdown_cell(
        "## The headline figures\n\n"
        "The thesis path (35 s of motion in the thesis's own timing) at the fastest the "
        "layout allows: the non-redundant 6-bar against its 1-DOR version, and the four "
        "non-redundant 8-bar layouts against all six joints actuated. Redundancy is not "
        "free: every added drive brings its rotor's inertia reflected through the 134:1 "
        "gearhead (N^2 J_m = 0.0215 kg m^2 at the joint, `MassParams.thesis()`), so an "
        "extra actuator both enlarges the wrench zonotope and makes the machine heavier to "
        "accelerate; the saturating joints in the table above say which effect wins."
    ),
    new_code_cell(
        """\
t = dict(zip(torque.preset, torque.path_s))
tv = dict(zip(volts.preset, volts.path_s))
head = pd.DataFrame(
    [
        {"layout": n, "torque limits (s)": round(t[n], 3), "with 12 V (s)": round(tv[n], 3),
         "vs redundant": round(t[n] / t[ref], 3)}
        for n, ref in [("6bar", "6bar-1dor"), ("6bar-1dor", "6bar-1dor"), ("8bar-a", "8bar-3dor"),
                       ("8bar-b", "8bar-3dor"), ("8bar-c", "8bar-3dor"), ("8bar-d", "8bar-3dor"),
                       ("8bar-3dor", "8bar-3dor")]
    ]
)
head"""
    ),
    new_code_cell(
        """\
fig, ax = plt.subplots(figsize=(9, 3.5))
colors = {0: "C3", 1: "C1", 2: "C2", 3: "C0"}
ax.bar(torque.preset, torque.path_s, color=[colors[d] for d in torque.dor], label="torque limits")
ax.plot(volts.preset, volts.path_s, "k_", ms=18, mew=2, label="with the 12 V range")
ax.set_ylabel("thesis path, minimum time (s)")
ax.tick_params(axis="x", rotation=45)
ax.set_title("bars coloured by degree of redundancy: red 0, orange 1, green 2, blue 3")
ax.legend()
fig.tight_layout()"""
    ),
    new_markdown_cell(
        "## The phase plane of the 6-bar with and without the fourth actuator\n\n"
        "The path speed against the path parameter, under the limit curve of the torque "
        "limits (the speed at which some joint saturates with zero path acceleration)."
    ),
    new_code_cell(
        """\
plans = {}
for n in ("6bar", "6bar-1dor"):
    robot = ro.RPPM.preset(n)
    plans[n] = plan_path(robot, Path.thesis(robot), grid=200)
    phase_plane_figure(plans[n]).axes[0].set_title(f"{n}: {plans[n].duration:.3f} s")"""
    ),
    new_markdown_cell(
        "## Point-to-point moves\n\n"
        "Minimum-time moves around each mechanism's start pose (`default_moves`: 4 cm either "
        "side along x, along y and diagonally, a 0.2 rad turn either side; those whose ends "
        "are within reach, away from singularities and inside the joint travel), at rest at "
        "both ends, with the joint travel and a distance from the singularities (every "
        "branch's |sin t2| >= 0.1) as constraints; the table gives their total time and the "
        "joints at their limit in each move. Every layout of a mechanism gets the same moves, "
        "except where a move's end is a parallel singularity of the layout (the all-elbow "
        "8-bar at phi = 0 loses its turn)."
    ),
    new_code_cell(
        """\
moves = compare_layouts(names, grid=60, moves=True, intervals=16)
moves[["preset", "dor", "moves", "moves_s", "move_saturating", "status"]].round(3)"""
    ),
    new_markdown_cell(
        "## Checks\n\n"
        "Every plan passed the independent fine re-sampling check (`plan_path` and `plan_move` "
        "only return plans that do); the convex TOPP agrees with toppra on the 6-bar's thesis "
        "path; adding the fourth actuator to the 6-bar does not slow the thesis path."
    ),
    new_code_cell(
        """\
from rppm_opt.planning import path_dynamics, toppra_parametrisation
from rppm_opt.problems.topp import PathDynamics, solve_topp

assert (torque.status == "optimal").all() and (volts.status == "optimal").all()
assert all(p.check.ok for p in plans.values())
robot = ro.RPPM.preset("6bar")
path = Path.thesis(robot)
pd_ = path_dynamics(robot, path, path.grid(200))
ours = solve_topp(PathDynamics(pd_.s, pd_.m, pd_.c, pd_.g, pd_.A, pd_.rate), plans["6bar"].limits)
theirs, _ = toppra_parametrisation(robot, path, path.grid(200))
assert abs(ours.duration / theirs - 1) < 0.01, (ours.duration, theirs)
assert (volts.path_s >= torque.path_s * (1 - 1e-6)).all()  # a voltage range never speeds up
assert t["6bar-1dor"] <= t["6bar"]
print("checks passed")"""
    ),
]


OPTIMAL_CONTROL = [
    new_markdown_cell(
        "# Optimal control in the loop\n\n"
        "The thesis's joint-space PID and hybrid laws against three model-based controllers "
        "on the simulated (calibrated) machine: computed torque in task space (`ctc`), the "
        "same with an internal preload that keeps every gear off its dead zone (`preload`), "
        "and a hybrid law whose force loop acts on the internal forces only "
        "(`hybrid-internal`). The laws, their gains and checks: docs/guide/optimal-control.md. "
        "The comparison's rows are cached in `benchmarks/controllers` (one JSON per run; "
        "without the cache the table below runs every case, about 25 minutes)."
    ),
    new_code_cell(SETUP),
    new_code_cell(
        """\
from rppm_opt.studies.controllers import (
    controller_comparison, internal_force_hold, preload_backlash, run_case)
from rppm_opt.figures.control import (
    plot_comparison, plot_errors, plot_preload, plot_torque_limits)

rows = controller_comparison(cache_dir="../benchmarks/controllers")
table = pd.DataFrame(rows)
cols = ["controller", "layout", "speed", "stop", "settled_joint_error_rad", "settled_x_error_m",
        "settled_y_error_m", "settled_orientation_error_rad", "max_wrist_force_n",
        "peak_command_ratio", "compute_p50_us", "compute_p99_us"]
table[[c for c in cols if c in table]]"""
    ),
    new_markdown_cell(
        "## Settled orientation error, every controller, layout and speed\n\n"
        "From 1 s on: in a redundant layout every controller starts from the offset between "
        "the pose the trajectory is rebased on and the first tracked pose (homing errors)."
    ),
    new_code_cell("plot_comparison(rows, 'settled_orientation_error_rad');"),
    new_markdown_cell(
        "## Error against time and the drive commands against their limit\n\n"
        "The thesis's PID layout (e1 s2 e2) at 3x the thesis's speed, first 30 s of the "
        "trajectory's own time."
    ),
    new_code_cell(
        """\
runs = {"pid+ff": run_case("pid", "6bar", 3.0, 30.0, feedforward="model"),
        "ctc": run_case("ctc", "6bar", 3.0, 30.0)}
plot_errors({k: r.log for k, r in runs.items()})
plot_torque_limits(runs["ctc"].log, title="ctc, 6-bar, 3x: drive commands, 4.2 N m limit");"""
    ),
    new_markdown_cell(
        "## The preload against 1 deg of gear play\n\n"
        "The 8-bar with all six drives, `ctc` without and with the preload (0.2 N m, the play "
        "compensated and not); errors against the simulator's true pose, since the encoders "
        "sit on the motor side."
    ),
    new_code_cell(
        """\
pairs = preload_backlash(duration=20.0, runs=True)
pd.DataFrame([r for r, _ in pairs])[["controller", "true_max_position_error_m",
    "true_max_orientation_error_rad", "max_wrist_force_n", "peak_command_ratio"]]"""
    ),
    new_code_cell(
        """\
logs = {r["controller"]: run.log for r, run in pairs}
plot_errors(logs, true_pose=True)
plot_preload(logs["ctc"], logs["preload+play"], tau_min=0.2);"""
    ),
    new_markdown_cell(
        "## Holding an internal force and a platform load\n\n"
        "1-DOR 6-bar along the thesis trajectory (first 20 s): the thesis hybrid law, with "
        "the model's feed-forward, the PID and `hybrid-internal`; wrist-force error against "
        "one reference for every law."
    ),
    new_code_cell(
        """\
hold = pd.DataFrame(internal_force_hold(duration=20.0))
hold[["case", "controller", "max_wrist_force_error_n", "max_internal_error_nm",
      "settled_x_error_m", "settled_y_error_m", "settled_orientation_error_rad"]]"""
    ),
    new_code_cell(
        """\
pre = {r["controller"]: r for r, _ in pairs}
key = "true_max_position_error_m"
assert pre["preload+play"][key] <= 0.5 * pre["ctc"][key]
for case in ("internal", "load"):
    err = hold[hold.case == case].set_index("controller")["max_wrist_force_error_n"]
    assert err["hybrid-internal"] <= 0.5 * err["hybrid"]
print("checks passed")"""
    ),
]


DESIGN = [
    new_markdown_cell(
        "# Designing the machine: geometry and actuation for exact force capability\n\n"
        "The thesis chose the RPPM's dimensions by hand and then computed what the machine "
        "could do. Here the dimensions are the unknowns: the wrench matrix, its zonotope facets "
        "and the IDS are CasADi functions of the pose and the geometry, so the worst-case "
        "capability over a task region is an NLP with exact derivatives in the dimensions "
        "(`rppm_opt.design`, IPOPT). The machine: the 8-bar with all six joints actuated, "
        "4.2 N m per joint; the region: 200 poses of the thesis test trajectory; the geometry: "
        "the symmetric machine (base radius, platform radius, l1, l2), each length within 0.5 "
        "to 1.5 times the thesis's, every branch with |sin t2| >= 0.2 at every region pose."
    ),
    new_code_cell(SETUP),
    new_code_cell(
        """\
from rppm_opt.design import optimize_geometry, task_region, rank_actuation, feasible_workspace
from rppm_opt.figures.design import plot_design, plot_capacity_maps

robot = ro.RPPM.thesis()
region = task_region(200)
designs = {s: optimize_geometry(robot, region=region, link_total=1.2 * s) for s in (1.0, 0.8, 1.2)}
pd.DataFrame(
    [
        {"total link length (m)": round(1.2 * s, 3), "thesis geometry (N)": round(d.before, 2),
         "optimised (N)": round(d.objective, 2), "gain %": round(100 * d.gain, 1),
         **{k: round(v, 4) for k, v in d.parameters.items()}, "status": d.status,
         "IPOPT (s)": round(d.solve_time, 2)}
        for s, d in designs.items()
    ]
)"""
    ),
    new_markdown_cell(
        "## The two machines over the task region\n\n"
        "Left and middle: each machine at the region's first pose, the region's poses "
        "coloured by their worst-case force (one scale), the worst pose marked. Right: the "
        "force along the region, with the poses that set the optimum. The optimised machine "
        "uses the bounds: the shortest upper arm, the longest forearm, the widest base."
    ),
    new_code_cell(
        """\
best = designs[1.0]
plot_design(best)
plt.show()"""
    ),
    new_markdown_cell(
        "## The price: the workspace\n\n"
        "The worst-case force over the whole plane at phi = 0.2 rad for both geometries: the "
        "optimised machine is built around the task region (white), and its reachable set "
        "shrinks to little more than it. A designer who needs more of the plane puts it in the "
        "region."
    ),
    new_code_cell(
        """\
plot_capacity_maps(best)
plt.show()"""
    ),
    new_markdown_cell(
        "## The smallest motors for the 20 N + 0.5 N m load\n\n"
        "The smallest torque limit with which every in-plane force of 20 N together with a "
        "moment of either sign up to 0.5 N m is reachable at every region pose, and the "
        "wrench-feasible workspace (where that load is held at 4.2 N m, phi = 0.2 rad)."
    ),
    new_code_cell(
        """\
motor = optimize_geometry(robot, region=region, objective="min_torque", load=(20.0, 0.5))
ws0 = feasible_workspace(robot, load=(20.0, 0.5), tau_max=4.2, phi=0.2)
ws1 = feasible_workspace(robot, motor.geometry, load=(20.0, 0.5), tau_max=4.2, phi=0.2)
pd.DataFrame(
    {"torque limit needed (N m)": [round(motor.before, 3), round(motor.objective, 3)],
     "load-feasible area at 4.2 N m (m^2)": [round(float(ws0.area[0]), 4), round(float(ws1.area[0]), 4)]},
    index=["thesis geometry", "optimised for the motor size"],
)"""
    ),
    new_code_cell(
        """\
fig, axes = plt.subplots(1, 2, figsize=(12, 5))
for ax, ws, name in zip(axes, (ws0, ws1), ("thesis geometry", "optimised")):
    im = ax.pcolormesh(ws.x, ws.y, np.where(ws.reachable[0], ws.torque_needed[0], np.nan), vmin=0, vmax=4.2, shading="auto")
    ax.contour(ws.x, ws.y, ws.feasible[0].astype(float), levels=[0.5], colors="w")
    ax.plot(region[:, 0], region[:, 1], "r.", ms=2)
    ax.set_aspect("equal"); ax.set_title(f"{name}: torque for 20 N + 0.5 N m (N m)")
fig.colorbar(im, ax=axes, shrink=0.8)
plt.show()"""
    ),
    new_markdown_cell(
        "## Which joints to actuate\n\n"
        "Every 8-bar layout with three actuators (non-redundant) and with four (1-DOR), thesis "
        "working modes, each with its own optimised geometry (60 region poses, one start each "
        "for speed), ranked by the optimised worst-case force."
    ),
    new_code_cell(
        """\
small = task_region(60)
ranks = {k: rank_actuation(k, region=small, starts=1) for k in (3, 4)}
pd.concat(
    [
        pd.DataFrame(
            [{"actuators": k, "actuated": " ".join(r.actuated), "preset": r.preset,
              "thesis geometry (N)": round(r.before, 2), "optimised (N)": round(r.after, 2),
              "status": r.result.status} for r in rows]
        )
        for k, rows in ranks.items()
    ]
).groupby("actuators").head(6)"""
    ),
    new_markdown_cell(
        "## Checks\n\n"
        "Each claim against an independent computation: the optimum re-evaluated by LP "
        "(HiGHS, per-direction capacity LPs at 72 load angles) from ordinary "
        "`RPPM(geometry=...)` wrench matrices at ten times the poses; the facet derivatives in "
        "the geometry against central differences of numeric wrench matrices; a derivative-"
        "free global search (CMA-ES, three seeds) reaching no better value; the thesis "
        "geometry's value against `problems.capability` on the thesis robot."
    ),
    new_code_cell(
        """\
import casadi as ca
from rppm_opt.design.checks import reevaluate, global_search
from rppm_opt.design.facets import facet_function
from rppm_opt.models.parametric import symmetric_vector, symmetric_geometry
from rppm_opt.problems.capability import batch_worst_force, zonotope_batch

fine = reevaluate(best, n_dirs=72)  # 2000 poses
assert fine.lp_worst <= best.objective * (1 + fine.direction_bound) + 1e-9
assert abs(fine.relative_gap) <= fine.spacing_change
A0 = np.array([robot.wrench_matrix(p) for p in region])
assert abs(batch_worst_force(zonotope_batch(A0, 4.2)).min() - best.before) < 1e-9 * best.before
A1 = np.array([ro.RPPM.thesis(geometry=best.geometry).wrench_matrix(p) for p in region])
assert abs(batch_worst_force(zonotope_batch(A1, 4.2)).min() - best.objective) < 1e-9 * best.objective

fn = facet_function(robot.layout)
P_, n_ = fn.size_in(2)
p0, pose = np.array([0.3, 0.11, 0.21, 0.19]), region[50]
sig = np.sign(np.array(fn(pose, symmetric_vector(p0), np.ones((P_, n_)), np.ones(n_))[3]))
ps = ca.SX.sym("p", 4)
cxy, _, h, _, _ = fn(ca.DM(pose), symmetric_vector(ps), ca.DM(sig), np.ones(n_))
jac = np.array(ca.Function("j", [ps], [ca.jacobian(4.2 * h / cxy, ps)])(p0))
I, J = np.triu_indices(n_, 1)
def caps(p):
    A = ro.RPPM.thesis(geometry=symmetric_geometry(*p)).wrench_matrix(pose)
    c = np.cross(A[:, I].T, A[:, J].T)
    return 4.2 * np.abs(c @ A).sum(axis=1) / np.linalg.norm(c[:, :2], axis=1)
for k in range(4):
    d = np.zeros(4); d[k] = 1e-6
    fd = (caps(p0 + d) - caps(p0 - d)) / 2e-6
    assert np.allclose(jac[:, k], fd, rtol=1e-5, atol=1e-5 * np.abs(fd).max())

gs = global_search(robot, region=region, seeds=(0, 1, 2), budget=600)
assert gs.best <= best.objective * (1 + 1e-6), (gs.values, best.objective)
print(f"LP at {len(fine.poses)} poses: {fine.lp_worst:.3f} N against {best.objective:.3f} N "
      f"(gap {100 * fine.relative_gap:+.3f} %, one fine step moves up to {100 * fine.spacing_change:.1f} %)")
print(f"CMA-ES from three seeds: {np.round(gs.values, 3)} N, gradient solution {best.objective:.3f} N")
print("checks passed")"""
    ),
]


NOTEBOOKS = {
    "01_thesis_chapter5.ipynb": CHAPTER5,
    "02_workspace_studies.ipynb": WORKSPACE,
    "03_control_run.ipynb": CONTROL,
    "04_simulated_machine.ipynb": TWIN,
    "05_what_redundancy_buys.ipynb": REDUNDANCY,
    "06_optimal_control.ipynb": OPTIMAL_CONTROL,
    "07_designing_the_machine.ipynb": DESIGN,
}


def build(execute: bool = False) -> list[Path]:
    """Write every notebook (and run it in place with ``execute``)."""
    paths = []
    for name, cells in NOTEBOOKS.items():
        nb = new_notebook(cells=cells)
        nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
        path = HERE / name
        if execute:
            from nbclient import NotebookClient

            NotebookClient(nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(HERE)}}).execute()
        nbformat.write(nb, path)
        paths.append(path)
    return paths


if __name__ == "__main__":
    for p in build(execute="--execute" in sys.argv):
        print(p)
