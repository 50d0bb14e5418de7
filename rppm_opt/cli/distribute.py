"""``rppm-opt distribute``: joint torques for a required platform wrench."""

from __future__ import annotations

from typing import Annotated

import numpy as np
import typer

from rppm_opt.cli._common import (
    ANALYSIS,
    Actuated,
    AsJson,
    Mechanism,
    Modes,
    Phi,
    Preset,
    TauMax,
    X,
    Y,
    app,
    at_pose,
    computing,
    console,
    finite,
    float_option,
    heading,
    print_json,
    table,
)
from rppm_opt.errors import OptionValueError


@app.command(rich_help_panel=ANALYSIS)
def distribute(
    fx: Annotated[float, float_option("required force x (N)")] = 20.0,
    fy: Annotated[float, float_option("required force y (N)")] = 0.0,
    mz: Annotated[float, float_option("required moment (N m)")] = 0.0,
    method: Annotated[str | None, typer.Option(help="one method; all of them when omitted")] = None,
    preset: Preset = None,
    mechanism: Mechanism = "8bar",
    actuated: Actuated = "s1,s2,s3,e1,e2,e3",
    modes: Modes = None,
    x: X = 0.25,
    y: Y = 0.18,
    phi: Phi = -np.pi / 12,
    tau_max: TauMax = "4.2",
    as_json: AsJson = False,
) -> None:
    """Joint torques for a required platform wrench, by every distribution method."""
    from rppm_opt.problems.distribution import METHODS
    from rppm_opt.problems.distribution import distribute as solve

    with computing():
        for option, value in (("--fx", fx), ("--fy", fy), ("--mz", mz)):
            finite(option, value)
        if method is not None and method not in METHODS:
            raise OptionValueError("--method", method, f"choose one of {', '.join(METHODS)}")
        robot, pose, a, limits = at_pose(preset, mechanism, actuated, modes, x, y, phi, tau_max)
        wrench = np.array([fx, fy, mz][: a.shape[0]])
        methods = (
            [method]
            if method
            else [m for m in METHODS if m != "nonredundant" or a.shape[0] == a.shape[1]]
        )
        results = {m: solve(a, wrench, limits, method=m) for m in methods}
    if as_json:
        print_json(
            {
                m: {
                    "tau": r.tau.tolist(),
                    "max_ratio": r.max_ratio,
                    "status": r.status.value,
                    "scale": r.scale,
                    "joints_at_limit": [robot.actuated[i] for i in r.joints_at_limit],
                    "solve_time_s": r.solve_time,
                    "backend": r.backend,
                }
                for m, r in results.items()
            }
        )
        return
    heading(f"{robot!r} at {pose}, wrench {wrench.tolist()}")
    rows = [
        (name, *(float(r.tau[i]) for r in results.values()))
        for i, name in enumerate(robot.actuated)
    ]
    rows += [
        ("max |tau|/limit", *(r.max_ratio for r in results.values())),
        ("status", *(r.status.value for r in results.values())),
        ("reachable fraction", *(r.scale for r in results.values())),
        ("solve time (us)", *(f"{1e6 * r.solve_time:.0f}" for r in results.values())),
    ]
    console.print(table("Joint torques (N m)", ["", *results], rows))
