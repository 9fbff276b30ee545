"""Time Delay Power Network energy bookkeeping (Artigas et al., IROS 2011) for the channel TDPA.

Each side of the channel splits the power at its port into the energy entering the channel (``e_in``)
and the energy leaving it (``e_out``), both cumulative and non-decreasing. Each side sends its ``e_in``
across; the other side's observer W = E_in(received, delayed) - E_out(local) must stay >= 0, and its
passivity controller dissipates whatever would make it negative. Delayed, lost or reordered energy
samples only make W smaller (E_in is monotone and the receiver keeps the largest value it has seen), so
the bookkeeping stays conservative under any delay, jitter or loss.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["PortEnergyCounter"]

FloatArray = NDArray[np.float64]


@dataclass
class PortEnergyCounter:
    """Cumulative in/out energies at one channel port [J], one entry per DoF."""

    n_dof: int
    e_in: FloatArray = field(init=False)
    e_out: FloatArray = field(init=False)
    e_in_remote: FloatArray = field(init=False)
    rejected: int = 0
    _t_accepted: float = 0.0

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.e_in = np.zeros(self.n_dof)
        self.e_out = np.zeros(self.n_dof)
        self.e_in_remote = np.zeros(self.n_dof)
        self._t_accepted = 0.0

    def receive(self, e_in_remote: FloatArray, now_s: float = 0.0, max_power_W: float = np.inf) -> FloatArray:
        """Take a received remote E_in; keeps the maximum (stale or reordered samples are harmless).

        A sample that is not finite, has the wrong shape, or grew faster than ``max_power_W`` since the
        last accepted sample (at ``now_s``, the receiver's clock [s]) is ignored and counted: one bogus
        packet must not switch the passivity controller off for good.
        """
        e = np.asarray(e_in_remote, dtype=np.float64)
        if self.plausible(e, now_s, max_power_W):
            self.e_in_remote = np.maximum(self.e_in_remote, e)
            self._t_accepted = now_s
            return self.e_in_remote
        self.rejected += 1
        return self.e_in_remote

    def plausible(self, e_in_remote: FloatArray, now_s: float = 0.0, max_power_W: float = np.inf) -> bool:
        """Whether :meth:`receive` would take this sample (finite, right shape, grown no faster than
        ``max_power_W`` since the last accepted one): the nodes check on arrival, so the sample is
        rejected and counted like any other malformed input instead of being dropped silently here."""
        e = np.asarray(e_in_remote, dtype=np.float64)
        if e.shape != self.e_in_remote.shape:
            return False
        budget = max_power_W * max(now_s - self._t_accepted, 1e-3)
        # per entry on Python floats (1..6 of them: cheaper than numpy reductions), the same IEEE arithmetic
        return all(math.isfinite(x) and x - r <= budget for x, r in zip(e.tolist(), self.e_in_remote.tolist()))

    def observer(self) -> FloatArray:
        """W = E_in(remote, received) - E_out(local) [J]."""
        return self.e_in_remote - self.e_out

    def account(self, power_into_channel: FloatArray, dt: float) -> None:
        """Book one tick of port power (positive: into the channel)."""
        p = np.asarray(power_into_channel, dtype=np.float64)
        self.e_in = self.e_in + np.maximum(p, 0.0) * dt
        self.e_out = self.e_out + np.maximum(-p, 0.0) * dt
