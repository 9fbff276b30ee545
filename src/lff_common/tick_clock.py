"""Elapsed nominal periods of a periodic control callback, on a steady clock (ROS-free).

An rcl timer that fires late by more than its period skips the missed calls: the next call comes at the
next multiple of the period. A controller that integrates its inputs with the nominal ``dt`` per call then
loses the time of every skipped call: the master's x_m (integrated from the device twist and sent to the
slave as x_cmd) drifts from the device's true position by V_m dt per missed tick, the device and slave
simulations run slower than the wall clock, and the energies of the TDPA observers miss those intervals.
:class:`TickClock` tells each call how many nominal periods it stands for, so the step can integrate
over the time that really passed (``MasterController.step(..., elapsed_ticks=k)``).

Counting: the call at steady time t belongs to slot S = floor((t - t0) / period + lead) (t0: the first
call; ``lead`` tolerates calls a little earlier than the first call's phase). A call is granted
max(1, S - I) periods, I the periods granted so far, so the total stays within about one period of the
wall clock either way: behind when the first call was later in its period than a later one by more than
``lead`` (the next late-enough call catches up), ahead after a call late by more than ``1 - lead``
periods (the next missed tick absorbs it). Nothing accumulates. A stall longer than ``max_elapsed`` periods is granted ``max_elapsed``
and the rest is dropped (counted in :attr:`TickClock.dropped`): integrating a long gap with held inputs
would be a guess, and the watchdogs handle gaps that long.
"""

from __future__ import annotations

import math

__all__ = ["TickClockError", "TickClock"]


class TickClockError(ValueError):
    """Invalid tick clock settings or clock readings."""


class TickClock:
    """``TickClock(period_s, max_elapsed=20)``; ``elapsed(now_s)`` -> periods this call stands for (>= 1)."""

    def __init__(self, period_s: float, max_elapsed: int = 20, lead: float = 0.25) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise TickClockError(f"period_s must be a finite number > 0, got {period_s!r}")
        if not (isinstance(max_elapsed, int) and max_elapsed >= 1):
            raise TickClockError(f"max_elapsed must be an int >= 1, got {max_elapsed!r}")
        if not (0.0 <= lead < 1.0):
            raise TickClockError(f"lead must be in [0, 1), got {lead!r}")
        self.period_s = float(period_s)
        self.max_elapsed = max_elapsed
        self.lead = float(lead)
        self._t0: float | None = None
        self.granted = 0  # periods granted so far (I)
        self.calls = 0
        self.missed = 0  # periods granted beyond one per call: the timer's skipped calls
        self.dropped = 0  # periods of stalls beyond max_elapsed, not integrated
        self.stalls = 0

    def elapsed(self, now_s: float) -> int:
        """Periods the call at steady time ``now_s`` [s] stands for (1 normally, k after k - 1 skipped)."""
        if not math.isfinite(now_s):
            raise TickClockError(f"clock reading must be finite, got {now_s!r}")
        self.calls += 1
        if self._t0 is None:
            self._t0 = now_s
            self.granted = 1
            return 1
        slot = math.floor((now_s - self._t0) / self.period_s + self.lead) + 1  # periods since t0, this call's
        k = slot - self.granted
        if k <= 1:
            self.granted += 1
            return 1
        if k > self.max_elapsed:
            self.stalls += 1
            self.dropped += k - self.max_elapsed
            k = self.max_elapsed
            self.granted = slot  # resynchronise: the dropped time is not integrated later either
        else:
            self.granted += k
        self.missed += k - 1
        return k
