"""The lab: the thesis's experiments as data, and the simulated machine calibrated to them.

- :mod:`.experiments`: every figure the thesis reports of its three runs on the 6-bar.
- :mod:`.calibrate`: runs the simulated machine on those experiments, compares, fits the
  unstated parameters, and the gain and clamp sweeps (cached on disk).
"""
