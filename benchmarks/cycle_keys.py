"""The fused cycle's identity across revisions: one cache key per controller configuration.

A refactor of the controllers or the cycle builder that changes no arithmetic leaves the
fused functions' serialised graphs unchanged, so :func:`rppm_opt.runtime.cycle.codegen.key`
(the CasADi version and every function's serialised graph, the key of the C cache) is the
same before and after. This prints that key for ten configurations (PID and hybrid, every
feed-forward, the distribution methods, an internal force, the 5-bar) after a 3 ms run of
each; run it at two revisions and compare the lines (equal keys: the same mathematics, and
the compiled cycles in the cache still hit).

Run it directly: ``python benchmarks/cycle_keys.py``.
"""

from __future__ import annotations

import numpy as np

import rppm_opt as ro
from rppm_opt.runtime import ControlLoop, HybridController, PIDController, simulate
from rppm_opt.runtime.cycle import codegen

#: name: (preset, controller factory)
CONFIGS = {
    "6bar-pid": ("6bar", PIDController),
    "thesis-pid-measured": ("8bar-3dor", lambda: PIDController(feedforward="measured")),
    "6bar-pid-model": ("6bar", lambda: PIDController(feedforward="model")),
    "5bar-pid": ("5bar", PIDController),
    "thesis-hybrid": ("8bar-3dor", HybridController),
    "6bar1-hybrid-model": ("6bar-1dor", lambda: HybridController(feedforward="model")),
    "thesis-hybrid-pinv": ("8bar-3dor", lambda: HybridController(method="pinv")),
    "thesis-hybrid-qp": ("8bar-3dor", lambda: HybridController(method="qp")),
    "thesis-hybrid-internal": (
        "8bar-3dor",
        lambda: HybridController(
            internal=np.array([0.3, -0.1, 0.2, 0.0, 0.4, -0.2]), force_space="internal"
        ),
    ),
    "5bar-hybrid": ("5bar", HybridController),
}


def keys() -> dict[str, str]:
    """The cache key of each configuration's fused functions."""
    loops = []
    run = ControlLoop.run

    def spy(self, *args, **kwargs):
        loops.append(self)
        return run(self, *args, **kwargs)

    out = {}
    ControlLoop.run = spy
    try:
        for name, (preset, make) in CONFIGS.items():
            robot = ro.RPPM.thesis() if preset == "8bar-3dor" else ro.RPPM.preset(preset)
            if "model" in name:
                opts = {"trajectory": "thesis", "feedforward": "model", "speed": 2.0}
            else:
                opts = {"trajectory": "hold"}
            simulate(robot, make(), duration=0.003, **opts)
            out[name] = codegen.key(loops[-1].cycle.symbolic.all_functions)
    finally:
        ControlLoop.run = run
    return out


if __name__ == "__main__":
    for name, key in keys().items():
        print(f"{name:24s} {key}")
