"""The machine in time: hardware interfaces, the simulated machine, control and the loop."""
