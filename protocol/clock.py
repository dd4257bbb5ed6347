"""The loop's clocks: real time (sleep, then spin to the deadline) and simulated (as fast as possible).

Both keep absolute deadlines, start + k * period, so pacing never drifts; `wait()` blocks until
the next deadline and returns how late it returned [s]. `now()` is the time since `start()` [s].
"""

from __future__ import annotations

import os
import time

from conditions.errors import ParameterError

_REALTIME_POLICIES = tuple(getattr(os, name) for name in ("SCHED_FIFO", "SCHED_RR") if hasattr(os, name))


def running_realtime() -> bool:
    """True when this process runs under a real-time scheduling class (SCHED_FIFO or SCHED_RR)."""
    try:
        return os.sched_getscheduler(0) in _REALTIME_POLICIES
    except (AttributeError, OSError):
        return False


class RealTimeClock:
    """Paces a loop at `period` on the wall clock: sleep until `spin_margin` before the deadline, then spin.

    Under a real-time scheduling class the clock only sleeps (a spinning SCHED_FIFO thread can
    starve the machine, and the kernel's timers are precise there). After a stall longer than a
    whole period the missed deadlines are skipped, not caught up in a burst, and counted.
    """

    realtime = True

    def __init__(self, period: float = 0.001, *, spin_margin: float = 0.0003, spin: bool | None = None) -> None:
        if not period > 0:
            raise ParameterError(f"the clock period must be positive, got {period!r}")
        if not 0 <= spin_margin <= period:
            raise ParameterError(f"the spin margin must be between 0 and the period, got {spin_margin!r}")
        self.period = float(period)
        self.spin_margin = float(spin_margin)
        self.spin = (not running_realtime()) if spin is None else bool(spin)
        self.missed = 0
        self._t0 = time.perf_counter()
        self._k = 0

    def start(self) -> None:
        """Restart the schedule: deadline k is start + k * period."""
        self.missed = 0
        self._k = 0
        self._t0 = time.perf_counter()

    def now(self) -> float:
        return time.perf_counter() - self._t0

    def wait(self) -> float:
        """Block until the next deadline; the lateness of the return [s]."""
        self._k += 1
        deadline = self._t0 + self._k * self.period
        clock = time.perf_counter
        remaining = deadline - clock()
        if self.spin:
            if remaining > self.spin_margin:
                time.sleep(remaining - self.spin_margin)
            while clock() < deadline:
                pass
        elif remaining > 0:
            time.sleep(remaining)
        late = clock() - deadline
        if late > self.period:
            skipped = int(late // self.period)
            self._k += skipped
            self.missed += skipped
        return late


class SimulatedClock:
    """Simulated time: `wait()` advances one period at once (speed None) or paced at `speed` x real time."""

    realtime = False

    def __init__(self, period: float = 0.001, speed: float | None = None) -> None:
        if not period > 0:
            raise ParameterError(f"the clock period must be positive, got {period!r}")
        if speed is not None and not speed > 0:
            raise ParameterError(f"the simulation speed must be a positive factor of real time, got {speed!r}")
        self.period = float(period)
        self.speed = speed
        self.missed = 0
        self._k = 0
        self._wall0 = time.perf_counter()

    def start(self) -> None:
        self._k = 0
        self._wall0 = time.perf_counter()

    def now(self) -> float:
        """Simulated time: ticks elapsed times the period."""
        return self._k * self.period

    def wait(self) -> float:
        """Advance one period; when paced, sleep to keep `speed` x real time and return the wall lateness."""
        self._k += 1
        if self.speed is None:
            return 0.0
        deadline = self._wall0 + self._k * self.period / self.speed
        remaining = deadline - time.perf_counter()
        if remaining > 0:
            time.sleep(remaining)
        return max(0.0, time.perf_counter() - deadline)
