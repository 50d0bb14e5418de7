"""Random wrench matrices and torque limits shared by the problems tests."""

from __future__ import annotations

import numpy as np


def random_case(seed: int, m: int | None = None, n: int | None = None, kind: int | None = None):
    """A random ``(A, limits)`` pair: 3xn (n = 3..6) or 2xn, symmetric/per-joint/asymmetric."""
    rng = np.random.default_rng(seed)
    m = m or int(rng.choice([2, 3]))
    n = n or int(rng.integers(m, 7))
    A = rng.normal(size=(m, n))
    kind = seed % 3 if kind is None else kind
    if kind == 0:
        limits = float(rng.uniform(0.5, 5.0))
    elif kind == 1:
        limits = rng.uniform(0.5, 5.0, n)
    else:
        limits = (-rng.uniform(0.2, 4.0, n), rng.uniform(0.2, 4.0, n))
    return A, limits, rng
