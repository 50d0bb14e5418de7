"""Capability maps of a workspace sweep: :func:`plot_map`.

:func:`plot_map` draws one variable of a sweep's dataset (:mod:`rppm_opt.studies.sweeps`:
the worst-case force, a capacity along a direction, the moment capacities, the conditioning)
over the platform centre (x, y) at one orientation for one layout, with the unreachable and
the singular poses in grey, the poses outside the joint limits or colliding hatched and the
bases marked. The dataset is an :class:`xarray.Dataset` (the ``studies`` extra).
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

import numpy as np

from rppm_opt.errors import require
from rppm_opt.problems.batch import PoseStatus

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["plot_map", "variable_label"]

# ---------------------------------------------------------------------- plots
_LABELS = {
    "worst_force": "worst-case force capacity (N)",
    "moment_ccw": "pure-moment capacity, ccw (N m)",
    "moment_cw": "pure-moment capacity, cw (N m)",
    "max_moment_ccw": "largest ccw moment (N m)",
    "inverse_condition": "inverse condition number (-)",
    "branch_sine": "smallest branch |sin t2| (-)",
}


def variable_label(variable: str, direction: str | None = None) -> str:
    """The axis label of a sweep variable, with its unit (``direction`` for ``"capacity"``)."""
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
    plt = require("matplotlib.pyplot", "figures", "rppm_opt's figures (rppm_opt.figures)")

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
    back = np.where(status == PoseStatus.UNREACHABLE, 0.93, 0.55)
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
        bad &= status != PoseStatus.UNREACHABLE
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
    cb.set_label(variable_label(variable, direction))
    return im
