"""The preload and internal-force cases of docs/guide/optimal-control.md, regenerated.

Usage (from the repository root)::

    python benchmarks/controller_cases.py [--json]

1. ``preload_backlash``: ``"ctc"`` without and with the internal preload (0.2 N m; play
   compensated and not) on the calibrated machine with 1 deg of gear play, the 8-bar with
   all six drives, the thesis trajectory's first 16 s: the true pose errors (the simulator's
   pose, which the motor-side encoders do not see) and the largest wrist force.
2. ``internal_force_hold``: the thesis hybrid law, with and without the model's
   feed-forward, ``"hybrid-internal"`` and the PID with feed-forward, on the 1-DOR 6-bar
   (first 20 s) holding an internal force (the start pose's null vector, 1 N m at its
   largest joint) and a platform load (10 N, 0, 0.2 N m): the wrist-force error against
   one reference for every law (:func:`rppm_opt.studies.controllers.wrist_force_errors`)
   and the settled pose errors.

Both are printed as the guide's markdown tables (seed 0).
"""

from __future__ import annotations

import argparse
import json

from rppm_opt.studies.controllers import internal_force_hold, preload_backlash


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = parser.parse_args()
    pre = preload_backlash(duration=16.0)
    hold = internal_force_hold(duration=20.0)
    if args.json:
        print(json.dumps({"preload": pre, "hold": hold}, indent=1, default=float))
        return
    print("| law | true position error (mm) | true orientation error (mrad) | wrist force (N) |")
    print("| --- | --- | --- | --- |")
    for r in pre:
        print(
            f"| `{r['controller']}` | {1e3 * r['true_max_position_error_m']:.2f} | "
            f"{1e3 * r['true_max_orientation_error_rad']:.2f} | {r['max_wrist_force_n']:.1f} |"
        )
    print()
    print("| case | law | wrist-force error (N) | settled x (mm) | settled phi (mrad) |")
    print("| --- | --- | --- | --- | --- |")
    for r in hold:
        print(
            f"| {r['case']} | `{r['controller']}` | {r['max_wrist_force_error_n']:.2f} | "
            f"{1e3 * r['settled_x_error_m']:.3g} | {1e3 * r['settled_orientation_error_rad']:.3g} |"
        )


if __name__ == "__main__":
    main()
