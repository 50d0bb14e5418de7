"""TODO docstring (split from studies/sweeps.py)."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import xarray as xr

from rppm_opt.problems.batch import (
    Status,
)

__all__ = ["plot_map"]

# ---------------------------------------------------------------------- plots
_LABELS = {
    "worst_force": "worst-case force capacity (N)",
    "moment_ccw": "pure-moment capacity, ccw (N m)",
    "moment_cw": "pure-moment capacity, cw (N m)",
    "max_moment_ccw": "largest ccw moment (N m)",
    "inverse_condition": "inverse condition number (-)",
    "branch_sine": "smallest branch |sin t2| (-)",
}


def _label(ds: xr.Dataset, variable: str, direction: str | None) -> str:
    if variable == "capacity":
        unit = "N m" if direction is not None and direction.startswith("m") else "N"
        return f"capacity along {direction} ({unit})"
    return _LABELS.get(variable, variable)


def plot_map(
    ds: xr.Dataset,
    variable: str = "worst_force",
    layout: str | None = None,
    phi: float | None = None,
    direction: str | None = None,
    ax: Any = None,
    limited: bool = True,
    vmax: float | None = None,
    cmap: str = "viridis",
):
    """Draw a map of ``variable`` over (x, y) at one ``phi`` for one layout.

    Points without a value are drawn light grey (unreachable) or dark grey (singular or
    degenerate); with ``limited`` the poses outside the joint limits or colliding are
    hatched. The bases are marked. Returns the matplotlib image.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        ax = plt.gca()
    sel = ds.sel(layout=layout) if layout is not None else ds.isel(layout=0)
    sel = sel.sel(phi=phi, method="nearest") if phi is not None else sel.isel(phi=0)
    da = sel[variable]
    if variable == "capacity":
        direction = direction if direction is not None else str(ds["direction"].values[0])
        da = da.sel(direction=direction)
    xs, ys = sel["x"].values, sel["y"].values
    extent = (xs[0], xs[-1], ys[0], ys[-1])
    status = sel["status"].values
    back = np.where(status == Status.UNREACHABLE, 0.93, 0.55)
    ax.imshow(back, origin="lower", extent=extent, cmap="gray", vmin=0, vmax=1, aspect="equal")
    im = ax.imshow(
        np.ma.masked_invalid(da.values),
        origin="lower",
        extent=extent,
        cmap=cmap,
        vmin=0.0,
        vmax=vmax,
        aspect="equal",
    )
    if limited:
        bad = ~(sel["within_joint_limits"].values & sel["collision_free"].values)
        bad &= status != Status.UNREACHABLE
        if bad.any():
            ax.contourf(
                xs, ys, bad.astype(float), levels=[0.5, 1.5], colors="none", hatches=["///"]
            )
    geometry = json.loads(ds.attrs["geometry"])
    bases = np.array(geometry["bases"])
    ax.plot(bases[:, 0], bases[:, 1], "k^", ms=7, label="bases")
    lab = str(sel["layout"].values)
    ax.set_title(f"{lab} ({sel['actuated'].values}), phi = {float(sel['phi']):.3f} rad")
    ax.set_xlabel("platform centre x (m)")
    ax.set_ylabel("platform centre y (m)")
    cb = ax.figure.colorbar(im, ax=ax, shrink=0.85)
    cb.set_label(_label(ds, variable, direction))
    return im
