"""Wall-clock pacing of the control loop on hardware: :class:`PacedClock`.

On a real machine (a CANopen bus in real time, the motor boards) the loop must start each
cycle on the grid ``start + k period``. :class:`PacedClock` sleeps to just before the next
tick and spins for the rest (a sleep alone wakes late by the scheduler's slack), counts the
ticks a long cycle missed instead of running late back to back, and records each wait's
lateness for the run's summary. The simulated machine needs no pacing: its time is the
simulation's.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from rppm_opt.errors import InvalidSettingError
from rppm_opt.runtime.log import percentiles

__all__ = ["PacedClock"]


class PacedClock:
    """Wall-clock pacing for hardware: waits for the next tick of the period, counts misses.

    The ticks are ``start + k period``. A sleep alone wakes late by the scheduler's slack
    (from tens of microseconds on an idle machine to milliseconds on a loaded or virtual
    one), so :meth:`wait` sleeps to ``spin_s`` before the tick and spins on the clock for
    the rest. A tick that has already passed when the wait begins (the cycle and whatever
    ran after it overran it) is *missed*: counted, and the clock waits for the next tick
    still ahead, so cycles stay on the grid instead of running late back to back.

    Attributes:
        missed: ticks missed so far.
        waits: waits so far (each ends at one tick).
        lateness_s: per wait, how long after its tick the wait returned, s (the first
            ``waits`` entries; ``capacity`` long).
        slack_s: time left to the tick when the last wait began, s (negative: missed).

    Args:
        period: the tick period, s.
        spin_s: how long before the tick the sleep ends and the spin begins, s.
        capacity: waits to keep the lateness of (the run's cycles).
        clock: the wall clock, s.
        sleep: the sleep (``time.sleep``; tests give their own).
    """

    def __init__(
        self,
        period: float,
        spin_s: float = 2e-4,
        capacity: int = 0,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (np.isfinite(period) and period > 0):
            raise InvalidSettingError(
                f"period must be a positive number of seconds, not {period!r}"
            )
        self.period = period
        self.spin_s = max(float(spin_s), 0.0)
        self._clock, self._sleep = clock, sleep
        self.next_tick = clock() + period
        self.missed = 0
        self.waits = 0
        self.slack_s = 0.0
        self.lateness_s = np.zeros(max(int(capacity), 0))

    def wait(self) -> None:
        """Return at the next tick still ahead (see the class docstring)."""
        clock, period = self._clock, self.period
        now = clock()
        self.slack_s = self.next_tick - now
        if self.slack_s <= 0.0:  # the tick went by during the cycle: missed
            passed = int(-self.slack_s // period) + 1
            self.missed += passed
            self.next_tick += passed * period
        tick = self.next_tick
        ahead = tick - clock() - self.spin_s
        if ahead > 0.0:
            self._sleep(ahead)
        now = clock()
        while now < tick:
            now = clock()
        if self.waits < self.lateness_s.size:
            self.lateness_s[self.waits] = now - tick
        self.waits += 1
        self.next_tick = tick + period

    def summary(self) -> dict:
        """Missed ticks, waits and the lateness percentiles (us) for the run's summary."""
        late = self.lateness_s[: min(self.waits, self.lateness_s.size)] * 1e6
        return {
            "missed_ticks": self.missed,
            "paced_waits": self.waits,
            "tick_lateness_us": percentiles(late),
        }
