"""Machines: one interface the control loop talks to, and its implementations as peers.

- :mod:`.base`: :class:`~rppm_opt.runtime.machines.base.Machine`, the interface (lifecycle,
  read, write, stop), with the :class:`~rppm_opt.runtime.machines.base.Reading` it returns.
- :mod:`.board`: a machine made of motor boards, a load-cell A/D and safety I/O (the lab's
  ISA boards), composed through the scalings.
- :mod:`.scaling`: encoder counts to radians, A/D counts to volts to newtons, voltage
  saturation.
- :mod:`.sim`: the simulated machine (MuJoCo plant, sensor error model, faults).
- :mod:`.canopen`: CiA 402 drives and an analog-input node over CANopen, with virtual
  nodes for a bus without hardware.
- :mod:`.replay`: a machine that replays the readings of a logged run.
"""
