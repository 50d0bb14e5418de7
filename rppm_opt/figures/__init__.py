"""Every figure of the project: the only package besides :mod:`rppm_opt.cli` that imports
matplotlib (install the ``figures`` extra).

- :mod:`.capability`: force polygons, torques against the platform angle, the manipulator.
- :mod:`.sweep`: capability maps of a sweep's dataset.
- :mod:`.plan`: a plan's phase plane and torques.
- :mod:`.run`: a run's joints, voltages, pose, wrist forces and the hybrid's figures.
- :mod:`.lab`: the calibration's gain and clamp sweeps.
"""
