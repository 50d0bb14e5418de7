"""Designing the machine: geometry and actuation optimised for exact force capability.

The wrench matrix, its zonotope facets and the IDS are CasADi functions of the pose and the
geometry (:mod:`rppm_opt.models.parametric`), so the worst case of a capability over a task
region is an epigraph NLP with exact derivatives in the dimensions, solved by IPOPT
(:mod:`.optimize`). The pieces:

- :mod:`.region`: the thesis's task region (the test trajectory's poses).
- :mod:`.facets`: the facets as expressions of (pose, geometry) and their closed form.
- :mod:`.optimize`: :func:`optimize_geometry` and its :class:`DesignResult`.
- :mod:`.layouts`: every actuation layout of the 8-bar ranked by its optimised value.
- :mod:`.workspace`: the wrench-feasible workspace of a geometry.
- :mod:`.checks`: LP re-evaluation on a finer region and a derivative-free global search.

Example:
    >>> import rppm_opt as ro
    >>> from rppm_opt.design import optimize_geometry
    >>> res = optimize_geometry(ro.RPPM.thesis())       # doctest: +SKIP
    >>> ro.RPPM.thesis(geometry=res.geometry)           # doctest: +SKIP
"""

from rppm_opt.design.layouts import LayoutRank, layouts, rank_actuation
from rppm_opt.design.optimize import (
    OBJECTIVES,
    PARAMETRISATIONS,
    STATUSES,
    ActiveFacet,
    DesignResult,
    Parametrisation,
    branch_sines,
    evaluate_geometry,
    optimize_geometry,
)
from rppm_opt.design.region import task_region
from rppm_opt.design.workspace import FeasibleWorkspace, feasible_workspace

__all__ = [
    "OBJECTIVES",
    "PARAMETRISATIONS",
    "STATUSES",
    "ActiveFacet",
    "DesignResult",
    "FeasibleWorkspace",
    "LayoutRank",
    "Parametrisation",
    "branch_sines",
    "evaluate_geometry",
    "feasible_workspace",
    "layouts",
    "optimize_geometry",
    "rank_actuation",
    "task_region",
]
