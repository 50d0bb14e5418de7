"""Geometry of the RPPM: link lengths, base positions and wrist offsets on the platform.

Branch ``j`` (1 = left, 2 = right, 3 = upper) is a base revolute (shoulder ``s_j``) at
``bases[j-1]``, a link of length ``links[j-1, 0]``, an elbow revolute (``e_j``), a link of
length ``links[j-1, 1]`` and a passive wrist revolute (``w_j``) on the platform, at
``wrist_offsets[j-1]`` from the platform centre in the platform frame (rotated by phi).

The thesis geometry: links 0.200 m, bases on an equilateral triangle of side 0.500 m, the
platform an equilateral triangle of edge 0.200 m with the wrists at its vertices and its
bottom edge (w1 -> w2) at angle phi.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rppm_opt.errors import GeometryError

__all__ = ["Geometry", "wrap_angle"]


def wrap_angle(a):
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def _as_array(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape != shape:
        raise GeometryError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise GeometryError(f"{name} has non-finite entries: {arr.tolist()}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Geometry:
    """Dimensions of the three branches and the platform (SI units).

    Attributes:
        links: (3, 2) lengths of link 1 (shoulder -> elbow) and link 2 (elbow -> wrist)
            of each branch.
        bases: (3, 2) shoulder positions in the global frame.
        wrist_offsets: (3, 2) wrist positions relative to the platform centre, in the
            platform frame.
    """

    links: np.ndarray = field(repr=True)
    bases: np.ndarray = field(repr=True)
    wrist_offsets: np.ndarray = field(repr=True)

    def __post_init__(self) -> None:
        links = _as_array("links", self.links, (3, 2))
        bases = _as_array("bases", self.bases, (3, 2))
        offsets = _as_array("wrist_offsets", self.wrist_offsets, (3, 2))
        if np.any(links <= 0):
            bad = [
                f"branch {j + 1} link {k + 1} = {links[j, k]:g} m"
                for j in range(3)
                for k in range(2)
                if links[j, k] <= 0
            ]
            raise GeometryError("link lengths must be positive: " + ", ".join(bad))
        for i in range(3):
            for j in range(i + 1, 3):
                if np.linalg.norm(bases[i] - bases[j]) < 1e-9:
                    raise GeometryError(f"bases of branches {i + 1} and {j + 1} coincide")
                if np.linalg.norm(offsets[i] - offsets[j]) < 1e-9:
                    raise GeometryError(f"wrists {i + 1} and {j + 1} coincide on the platform")
        d1, d2 = offsets[1] - offsets[0], offsets[2] - offsets[0]
        if abs(d1[0] * d2[1] - d1[1] * d2[0]) < 1e-12:
            raise GeometryError("the three wrists are collinear: the platform is degenerate")
        object.__setattr__(self, "links", links)
        object.__setattr__(self, "bases", bases)
        object.__setattr__(self, "wrist_offsets", offsets)

    @classmethod
    def thesis(cls, l: float = 0.2, base_side: float = 0.5) -> Geometry:
        """The RPPM as built: equal links ``l``, equilateral base and platform (edge ``l``)."""
        h = 0.5 * base_side * np.sqrt(3.0)
        t = np.tan(np.pi / 6)
        return cls(
            links=np.full((3, 2), l),
            bases=[[0.0, 0.0], [base_side, 0.0], [0.5 * base_side, h]],
            wrist_offsets=[
                [-l / 2, -(l / 2) * t],
                [l / 2, -(l / 2) * t],
                [0.0, l / (2 * np.cos(np.pi / 6))],
            ],
        )

    def reach(self, branch: int) -> tuple[float, float]:
        """Inner and outer radius of the annulus branch ``branch`` (1-based) can reach."""
        a, b = self.links[branch - 1]
        return abs(a - b), a + b

    def edge(self, i: int, j: int) -> float:
        """Distance between wrists ``i`` and ``j`` (1-based) on the platform."""
        return float(np.linalg.norm(self.wrist_offsets[i - 1] - self.wrist_offsets[j - 1]))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Geometry):
            return NotImplemented
        return all(
            np.array_equal(getattr(self, k), getattr(other, k))
            for k in ("links", "bases", "wrist_offsets")
        )

    def __hash__(self) -> int:
        return hash(tuple(np.concatenate([self.links, self.bases, self.wrist_offsets]).ravel()))
